"""Evaluation against ground truth: pixel metrics (AUROC, within-row AUROC, MaxF, AP and the
rates at the MaxF threshold, beside the row prior), ``eval`` of a checkpoint, and the
prequential figures of a stream with their counts on disk."""
