"""Self-supervised PU labels from the vehicle's own trajectory (issue 4)."""

from online_trav.labeling.labeler import LabelDetail, Labeler, label_frame

__all__ = ["LabelDetail", "Labeler", "label_frame"]
