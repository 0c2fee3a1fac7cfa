"""The live loop of `online-trav stream`: the session that predicts, labels and remembers
each frame; the background trainer at two speeds and the guards on what it publishes; the
predictor and the snapshots it reads; the cached features of the replay memory; the ordered
worker and the real-time pacer."""
