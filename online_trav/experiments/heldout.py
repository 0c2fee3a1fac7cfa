"""Held-out figures of a stream's final model: frames it never trained on, scored beside
the three position priors.

A stream's prequential figures are honest about time but are its own frames, and a short
stretch of route is decided by position. So ``stream`` scores its final published model on
another drive of the same conditions: for a synthetic source another seed of the world
(``seed + 1``), for any source the spec the user names; frames spread evenly over the span
the stream drove (``evaluation.heldout_frames`` of them).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from urllib.parse import urlencode

from online_trav.config import Config
from online_trav.eval.evaluate import evaluate_model
from online_trav.experiments.training_labels import label_masks_of
from online_trav.frames import Frame
from online_trav.sources import open_source, parse_spec

log = logging.getLogger(__name__)

NONE = "none"
"""``--heldout none``: no held-out figures."""


def heldout_spec(streamed: str, named: str | None) -> str | None:
    """The held-out source: ``named`` (None with ``none``), else for a synthetic source the
    same spec one seed on, else None (a recorded drive has no other drive we could know)."""
    if named is not None:
        return None if named == NONE else named
    scheme, target, params = parse_spec(streamed)
    if scheme != "synthetic":
        return None
    try:
        seed = int(params.get("seed", 0))
    except ValueError:
        return None  # the source itself refuses a bad seed, with its own message
    return f"{scheme}:{target}?{urlencode({**params, 'seed': seed + 1})}"


def heldout_frames(spec: str, config: Config, span: int) -> tuple[str, Iterable[Frame], int]:
    """The held-out source's frames: ``evaluation.heldout_frames`` spread over its first
    ``span`` frames (all of them where it has fewer); with the selection in the spec."""
    wanted = config.evaluation.heldout_frames
    probe = open_source(spec, config)
    span = min(span, len(probe)) if span else len(probe)
    stride = max(1, span // wanted)
    source = open_source(spec, config, 0, min(span, stride * wanted), stride)
    return f"{spec} frames 0-{min(span, stride * wanted) - 1} stride {stride}", source, len(source)


def score_heldout(
    checkpoint: Path, run_dir: Path, spec: str, config: Config, span: int, progress
) -> dict:
    """``evaluate_model`` of ``checkpoint`` on the held-out frames, with the label-position
    prior of the run's stored labels; ``progress`` wraps the frames (a bar)."""
    where, frames, count = heldout_frames(spec, config, span)
    log.info("scoring the final model on %d held-out frames of %s", count, spec)
    result = evaluate_model(
        checkpoint, progress(frames, count, "held-out"), config, label_masks=label_masks_of(run_dir)
    )
    return {"frames_spec": where, **result}
