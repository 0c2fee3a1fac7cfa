"""What a run shows and measures: the viewer and the streaming metrics."""

from __future__ import annotations

from pydantic import Field

from online_trav.config.base import Section


class VizConfig(Section):
    max_points: int = Field(
        20000,
        gt=0,
        description="scan points logged per frame (subsampled; a 32 x 1024 scan is logged at"
        " every second point)",
    )
    jpeg_quality: int | None = Field(
        85,
        ge=1,
        le=100,
        description="camera images and score heatmaps are logged as JPEG of this quality"
        " (None: raw RGB, about 4 times the size)",
    )
    score_threshold: float = Field(
        0.5, ge=0, le=1, description="score shown as traversable in the thresholded mask"
    )
    grid_every: int = Field(
        5,
        ge=0,
        description="the traversability grid (world/grid, a 200 x 200 RGBA texture at the"
        " default size) is logged every this many mapped frames (0: never)",
    )


class EvalConfig(Section):
    bins: int = Field(100000, gt=1, description="score histogram bins of the streaming metrics")
    row_bins: int = Field(
        1000,
        gt=1,
        description="score bins per image row of the within-row AUROC's histograms (memory:"
        " rows x row_bins x 2 counts)",
    )
    location_bins: int = Field(
        64,
        ge=0,
        description="score bins per pixel location of the position-free AUROC's histograms"
        " in eval, compare and report (memory: H x W x location_bins x 2 int32 counts per"
        " scorer and condition); 0 leaves the figure and the 2-D priors out",
    )
    heldout_frames: int = Field(
        100,
        ge=0,
        description="held-out frames a stream's final model is scored on (another seed of a"
        " synthetic world, or --heldout SPEC), spread over the frames it streamed; 0: none",
    )
    hazard_min_pixels: int = Field(
        20,
        ge=1,
        description="the hazard figure (frames with gt_hazards): a hazard in a frame is"
        " scored against the traversable ground around it where it has at least this many"
        " pixels outside the ignore band",
    )
    hazard_window: float = Field(
        1.0,
        ge=0,
        description="the hazard figure's window around a hazard: its bounding box grown on"
        " each side by this times the box's larger side (at least 8 pixels), clipped to the"
        " image",
    )
