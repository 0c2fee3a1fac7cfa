"""Self-supervised PU labels from the vehicle's own trajectory: the trajectory buffer, wheel
contact points, LiDAR denoising and occlusion filtering, projection into the image, growth to
image segments, the corridor fallback for image-only sources, label metrics and the
``label`` command's run."""

from online_trav.labeling.labeler import LabelDetail, Labeler, label_frame

__all__ = ["LabelDetail", "Labeler", "label_frame"]
