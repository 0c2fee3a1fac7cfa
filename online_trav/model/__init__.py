"""The traversability network (docs/design.md, "Model"): ResNet backbone and PSPNet encoder,
FastFlow, heads, losses, the bank readout, augmentations, image preparation, and the
predictor's folded and traced copy."""

from online_trav.model.loss import total_loss
from online_trav.model.torch_model import TravModel

__all__ = ["TravModel", "total_loss"]
