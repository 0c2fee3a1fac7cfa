"""What an online run's checkpoint holds and how a resumed trainer takes it back: the
scoring average whole, the trainer's heads and their Adam state, the counters, the
schedule's credit and the generator. ``OnlineTrainer`` inherits the two methods."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from online_trav.learning.checkpoint import RESUME_ADVICE, load_checkpoint, save_checkpoint

log = logging.getLogger(__name__)


def read_state(path: Path, resume: bool, warm: bool, stored: int) -> dict | None:
    """The run's checkpoint when resuming (None otherwise). A run killed before its first
    checkpoint resumes from the warm start (``warm``) or from scratch, and keeps the
    ``stored`` frames of its replay memory."""
    if not resume:
        return None
    if not path.is_file():
        log.warning(
            "--resume: %s does not exist (the run stopped before its first checkpoint):"
            " the trainer starts from %s and keeps the %d frames of the replay memory",
            path,
            "the --init weights" if warm else "scratch",
            stored,
        )
        return None
    return load_checkpoint(path, RESUME_ADVICE)


class CheckpointedTrainer:
    """The checkpoint half of ``OnlineTrainer``: it uses the trainer's model, average,
    optimisers, counters and generator."""

    def _resume(self, state: dict) -> None:
        """Weights, optimisers, counters and generator from the run's checkpoint.

        The checkpoint keeps the scoring average whole but only the trainer's heads (see
        ``save``): the trainer's encoder goes on from the average's, with a fresh Adam."""
        average = state.get("average")
        if average is not None:
            self.model.load_state_dict(average["model"])
        missing, unexpected = self.model.load_state_dict(state["model"], strict=False)
        if unexpected or (missing and average is None):
            raise ValueError(
                f"{self.checkpoint_path} does not fit the model: "
                f"missing {missing[:3]}, unexpected {unexpected[:3]}"
            )
        if "head_optimizer" in state:
            groups = len(state["head_optimizer"]["param_groups"])
            if groups == len(self.head_optimizer.param_groups):
                self.head_optimizer.load_state_dict(state["head_optimizer"])
            else:  # written before the local branch had a learning rate of its own
                log.warning("%s: the heads' Adam starts afresh", self.checkpoint_path)
            if self.encoder_optimizer is not None and state.get("encoder_optimizer"):
                self.encoder_optimizer.load_state_dict(state["encoder_optimizer"])
            self.head_steps = int(state["head_steps"])
            self.encoder_steps = int(state["encoder_steps"])
            self._credit.update(state.get("credit", {}))
        else:  # a checkpoint of the single-speed trainer: its steps were encoder steps
            log.warning(
                "%s predates two-speed learning: optimisers start afresh", self.checkpoint_path
            )
            self.encoder_steps = int(state["step"])
        self.version = int(state["model_version"])
        self.gen.set_state(state["generator"])
        log.warning(
            "resumed online training at %d head and %d encoder steps (model version %d) from %s",
            self.head_steps,
            self.encoder_steps,
            self.version,
            self.checkpoint_path,
        )

    def save(self) -> None:
        """Only what resuming needs: the scoring average whole, the trainer's heads and
        their Adam state. The trainer's encoder differs from the average's only by the last
        few steps' noise, and its Adam moments rebuild within a few steps; storing both
        tripled the file (214 MB against 66 MB for the default model)."""
        weights = self.model.state_dict()
        if self.average is not None:
            weights = {k: v for k, v in weights.items() if self.model.is_head(k)}
        save_checkpoint(
            self.checkpoint_path,
            weights,
            self.config,
            head_steps=self.head_steps,
            encoder_steps=self.encoder_steps,
            model_version=self.version,
            head_optimizer=self.head_optimizer.state_dict(),
            credit=self._credit,
            warm_start=self.warm_start,
            generator=self.gen.get_state(),
            **({"average": self.average.state_dict()} if self.average is not None else {}),
        )
        self._last_checkpoint = time.monotonic()
