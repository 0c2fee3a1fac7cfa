"""Traversability model: ResNet + PSPNet encoder, FastFlow, heads, losses (DESIGN.md)."""

from online_trav.model.loss import total_loss
from online_trav.model.torch_model import TravModel

__all__ = ["TravModel", "total_loss"]
