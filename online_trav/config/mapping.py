"""The rolling traversability grid around the vehicle (``online_trav/mapping/``)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from online_trav.config.base import Section


class MappingConfig(Section):
    enabled: bool = Field(
        True,
        description="fuse each scored frame's LiDAR points into a grid around the vehicle,"
        " in the odometry frame (summary.json 'grid', the viewer's world/grid)",
    )
    cell_m: float = Field(0.2, gt=0, description="side of a grid cell (m)")
    extent_m: float = Field(
        40.0, gt=0, description="side of the square grid, centred on the vehicle (m)"
    )
    min_range_m: float = Field(
        1.0,
        gt=0,
        description="fusion weight of a point is 1 / max(range, this): near returns, whose"
        " pixels are sharpest and whose cells are smallest in the image, count most",
    )
    max_footprint_m: float | None = Field(
        0.5,
        gt=0,
        description="returns whose pixel row spans more ground than this are not fused"
        " (null: all): on flat ground the span is range^2 / (camera height x fy), so far"
        " returns take the score of a pixel that covers many cells, and odometry's heading"
        " error moves them most; the grid keeps its extent, filled as the vehicle drives",
    )
    fuse: Literal["score", "ground_truth_labels"] = Field(
        "score",
        description="what the points take from their pixel: the model's score, or (a check"
        " of the projection and fusion alone) the frame's ground-truth mask, 255 left out",
    )
    truth_samples: int = Field(
        2,
        ge=1,
        description="evaluation on the ground: a cell's ground truth is sampled at this many"
        " points a side; a cell whose samples disagree straddles a border and is ignored",
    )

    @model_validator(mode="after")
    def _cells(self) -> MappingConfig:
        if self.extent_m / self.cell_m < 2:
            raise ValueError(
                f"extent_m {self.extent_m:g} holds fewer than 2 cells of {self.cell_m:g} m"
            )
        return self

    @property
    def cells(self) -> int:
        """Cells per side of the grid."""
        return int(round(self.extent_m / self.cell_m))
