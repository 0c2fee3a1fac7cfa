"""Training: the offline trainer and the checkpoints it writes."""
