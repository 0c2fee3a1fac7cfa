"""What an online run's checkpoint holds and how a resumed trainer takes it back: the
scoring average whole, the trainer's heads and their Adam state, the counters, the
schedule's credit and the generator."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from online_trav.learning.checkpoint import load_checkpoint, save_checkpoint

if TYPE_CHECKING:
    from online_trav.online.trainer import OnlineTrainer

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
    return load_checkpoint(path)

def resume_trainer(trainer: OnlineTrainer, state: dict) -> None:
    """Weights, optimisers, counters and generator from the run's checkpoint.

    The checkpoint keeps the scoring average whole but only the trainer's heads (see
    ``save``): the trainer's encoder goes on from the average's, with a fresh Adam."""
    average = state.get("average")
    if average is not None:
        trainer.model.load_state_dict(average["model"])
    missing, unexpected = trainer.model.load_state_dict(state["model"], strict=False)
    if unexpected or (missing and average is None):
        raise ValueError(
            f"{trainer.checkpoint_path} does not fit the model: "
            f"missing {missing[:3]}, unexpected {unexpected[:3]}"
        )
    if "head_optimizer" in state:
        trainer.head_optimizer.load_state_dict(state["head_optimizer"])
        if trainer.encoder_optimizer is not None and state.get("encoder_optimizer"):
            trainer.encoder_optimizer.load_state_dict(state["encoder_optimizer"])
        trainer.head_steps = int(state["head_steps"])
        trainer.encoder_steps = int(state["encoder_steps"])
        trainer._credit.update(state.get("credit", {}))
    else:  # a checkpoint of the single-speed trainer: its steps were encoder steps
        log.warning(
            "%s predates two-speed learning: optimisers start afresh", trainer.checkpoint_path
        )
        trainer.encoder_steps = int(state["step"])
    trainer.version = int(state["model_version"])
    trainer.gen.set_state(state["generator"])
    log.warning(
        "resumed online training at %d head and %d encoder steps (model version %d) from %s",
        trainer.head_steps,
        trainer.encoder_steps,
        trainer.version,
        trainer.checkpoint_path,
    )


def save_trainer(trainer: OnlineTrainer) -> None:
    """Only what resuming needs: the scoring average whole, the trainer's heads and
    their Adam state. The trainer's encoder differs from the average's only by the last
    few steps' noise, and its Adam moments rebuild within a few steps; storing both
    tripled the file (214 MB against 66 MB for the default model)."""
    weights = trainer.model.state_dict()
    if trainer.average is not None:
        weights = {k: v for k, v in weights.items() if trainer.model.is_head(k)}
    save_checkpoint(
        trainer.checkpoint_path,
        weights,
        trainer.config,
        head_steps=trainer.head_steps,
        encoder_steps=trainer.encoder_steps,
        model_version=trainer.version,
        head_optimizer=trainer.head_optimizer.state_dict(),
        credit=trainer._credit,
        warm_start=trainer.warm_start,
        generator=trainer.gen.get_state(),
        **({"average": trainer.average.state_dict()} if trainer.average is not None else {}),
    )
