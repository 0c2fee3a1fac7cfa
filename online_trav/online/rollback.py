"""The weights of the last publish, for the trainer and for its average, to go back to when
the publish guard rejects what followed: the heads after head steps, the whole network
after an encoder step (with the heads kept at the last publish, whichever kind it was)."""

from __future__ import annotations

import torch

from online_trav.model import TravModel
from online_trav.online.adaptation import KINDS


class Rollback:
    def __init__(self, model: TravModel, scoring: torch.nn.Module) -> None:
        """``model``: the trainer's weights; ``scoring``: those the predictor gets (the
        running average's, or the trainer's own: then it is kept once)."""
        self.models = {"trainer": model}
        if scoring is not model:
            self.models["average"] = scoring
        self.is_head = model.is_head
        self._kept = {part: self._copy(part) for part in KINDS}

    def keep(self, kind: str) -> None:
        """Weights of ``kind`` (``head`` or ``encoder``: what changed) were just published."""
        self._kept["head"] = self._copy("head")
        if kind == "encoder":
            self._kept["encoder"] = self._copy("encoder")

    def restore(self, kind: str) -> None:
        """Back to the weights of the last publish, in the trainer and its average."""
        for part in ("encoder", "head") if kind == "encoder" else ("head",):
            for name, model in self.models.items():
                model.load_state_dict(self._kept[part][name], strict=False)

    def _copy(self, part: str) -> dict[str, dict[str, torch.Tensor]]:
        return {
            name: {
                k: v.detach().clone()
                for k, v in model.state_dict().items()
                if part == "encoder" or self.is_head(k)
            }
            for name, model in self.models.items()
        }
