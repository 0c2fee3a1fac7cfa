"""The layers of ``Prequential.figure``, each drawn on one matplotlib axis: the running
curves beside the row prior and the recovery target, then the marks of the run (where
training starts, the updates the publishing guard rejected, the condition changes)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from online_trav.eval.metrics import ROW_ONLY_WITHIN_ROW

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def draw_curves(ax: Axes, series: list[dict], recovery_auroc: float) -> None:
    """The running AUROC, its within-row AUROC dotted in the same colour, the row prior
    dashed with its within-row AUROC (0.5) as a thin line, and the recovery target."""
    frames = [r["frame"] for r in series]
    line = ax.plot(frames, [r["auroc"] for r in series], label="online model")[0]
    ax.plot(
        frames,
        [r["within_row_auroc"] for r in series],
        ":",
        color=line.get_color(),
        label="online model, within-row",
    )
    prior = ax.plot(frames, [r["reference_auroc"] for r in series], "--", label="row prior")[0]
    ax.axhline(
        ROW_ONLY_WITHIN_ROW,
        color=prior.get_color(),
        lw=0.6,
        label="row prior, within-row",
    )
    ax.axhline(
        recovery_auroc,
        color="grey",
        lw=0.8,
        ls=":",
        label=f"recovery target (AUROC {recovery_auroc:g})",
    )


def draw_marks(
    ax: Axes,
    start: int | None,
    what: str,
    rejected: list[int] | None,
    conditions: list[tuple[int, str]],
) -> None:
    """``what`` happened at frame ``start`` (where training starts), a tick at the foot
    for each update the guard rejected, and a labelled line where each condition begins
    (``conditions``: its first frame and its name)."""
    if start is not None:
        ax.axvline(start, color="tab:green", lw=1.2, ls="--", label=f"{what} (frame {start})")
    if rejected:
        ax.plot(
            rejected,
            [0.31] * len(rejected),
            "|",
            color="tab:red",
            ms=8,
            label=f"updates rejected by the guard ({len(rejected)})",
        )
    for first, condition in conditions:
        ax.axvline(first, color="k", lw=0.8)
        ax.text(first, 1.0, f" {condition}", va="top", fontsize=9)
