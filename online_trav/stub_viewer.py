"""The viewer that shows nothing, for runs without ``--viz`` (``none``): it answers every
log call of ``viz.Viewer`` (and ``close``) and does nothing, so the code that logs need not
ask whether anyone watches. It lives apart from ``viz`` so that it needs no rerun import."""

from __future__ import annotations

from typing import Any


class NoViewer:
    enabled = False  # whether a viewer shows anything: the labeler keeps its detail for one

    def log_frame(self, *args: Any) -> None:
        pass

    def log_label(self, *args: Any) -> None:
        pass

    def log_prediction(self, *args: Any) -> None:
        pass

    def log_ground_truth(self, *args: Any) -> None:
        pass

    def log_scalars(self, *args: Any) -> None:
        pass

    def log_scored_points(self, *args: Any) -> None:
        pass

    def log_grid(self, *args: Any) -> None:
        pass

    def close(self) -> None:
        pass
