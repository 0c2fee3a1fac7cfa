"""Where online learning runs: ``online.device`` resolved once, never silently changed.

``auto`` takes the GPU when torch sees one; ``cuda`` without one is an error rather than a
quiet fall back to the CPU, because a vehicle configured for its GPU and running on two
cores would miss every frame deadline without saying why.
"""

from __future__ import annotations

import torch


def resolve_device(name: str) -> torch.device:
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N`` as a torch device; raises ValueError when
    CUDA is asked for and torch has none."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}"
        raise ValueError(
            f"online.device={name}: torch {torch.__version__} ({build}) sees no CUDA device;"
            " use online.device=cpu or auto"
        )
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"online.device={name}: expected auto, cpu or cuda[:N]")
    return device


def synchronize(device: torch.device) -> None:
    """Wait for the work queued on the current stream of ``device`` (a no-op on the CPU):
    a snapshot copied on the trainer's stream must be complete before the predictor's
    stream reads it."""
    if device.type == "cuda":
        torch.cuda.current_stream(device).synchronize()
