"""The layers of ``Prequential.figure``, each drawn on one matplotlib axis: the running
curves (AUROC, within-row, position-free) beside the row prior and the recovery target,
then the marks of the run (where training starts, the updates the publishing guard
rejected, the condition changes)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from online_trav.eval.metrics import ROW_ONLY_WITHIN_ROW
from online_trav.eval.position_free import POSITION_ONLY

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def draw_curves(ax: Axes, series: list[dict], recovery_auroc: float) -> None:
    """The running AUROC, its within-row AUROC dotted and its position-free AUROC dash-dot
    in the same colour, the row prior dashed with its within-row and position-free AUROC
    (0.5 both) as thin lines, and the recovery target. Series rows of a state saved before
    the position-free figure existed have none (a gap in its curve)."""
    frames = [r["frame"] for r in series]
    line = ax.plot(frames, [r["auroc"] for r in series], label="online model")[0]
    for key, style, what in (
        ("within_row_auroc", ":", "within-row"),
        ("position_free_auroc", "-.", "position-free"),
    ):
        values = [r.get(key) for r in series]
        ax.plot(frames, values, style, color=line.get_color(), label=f"online model, {what}")
    prior = ax.plot(frames, [r["reference_auroc"] for r in series], "--", label="row prior")[0]
    for level, style, what in (
        (ROW_ONLY_WITHIN_ROW, "-", "within-row"),
        (POSITION_ONLY, "-.", "position-free"),
    ):
        ax.axhline(level, color=prior.get_color(), lw=0.6, ls=style, label=f"row prior, {what}")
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
