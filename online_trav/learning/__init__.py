"""Training outside the live loop: the offline trainer on a label set, the training step on
images that it shares with the online trainer's encoder steps, one-file checkpoints (loaded
weights-only), and the device the live loop runs on (``online.device``, resolved once)."""
