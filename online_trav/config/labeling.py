"""How self-supervised labels are made: LiDAR wheel strips and their filters, or the
corridor fallback of image-only sources."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from online_trav.config.base import Section


class CorridorConfig(Section):
    """Fallback self-supervision for sources without LiDAR or poses: a fixed driving corridor
    on flat ground in front of the camera is marked positive (never taken from the masks)."""

    camera_height: float = Field(1.5, gt=0, description="camera height above the ground (m)")
    width: float = Field(2.0, gt=0, description="corridor width, about the vehicle's (m)")
    pitch_deg: float = Field(0.0, description="camera pitch, positive looking down (deg)")
    near: float = Field(3.0, gt=0, description="corridor start ahead of the camera (m)")
    look_ahead: float = Field(12.0, gt=0, description="corridor end ahead of the camera (m)")
    focal_fraction: float = Field(
        0.9, gt=0, description="assumed fx = fy = fraction * image width, without calibration"
    )
    horizon_fraction: float = Field(
        0.5, ge=0, le=1, description="assumed principal-point row / height, without calibration"
    )


class DenoiseConfig(Section):
    """Dynamic-radius outlier removal (DROR) of airborne returns (dust, rain, snow): a return
    is kept when it has enough neighbours within a radius that grows with its range, because
    the spacing of true surface returns grows with range too."""

    enabled: bool = Field(True, description="remove airborne returns before occlusion filtering")
    min_neighbours: int = Field(3, ge=1, description="neighbours a return needs within its radius")
    radius_min_m: float = Field(0.1, gt=0, description="search radius close to the sensor (m)")
    radius_per_m: float = Field(
        0.03,
        ge=0,
        description="radius growth per metre of range (multiplier x angular step;"
        " above a 32-beam LiDAR's ring spacing, so thin poles and canopies keep neighbours)",
    )


class OcclusionConfig(Section):
    """A contact point is occluded when LiDAR returns just above its line of sight are nearer
    than it (spherical coordinates of the labelled frame's scan)."""

    enabled: bool = Field(True, description="drop occluded contact points")
    azimuth_bin_deg: float = Field(0.5, gt=0, description="azimuth cell of the range grid (deg)")
    elevation_bin_deg: float = Field(0.1, gt=0, description="elevation cell of the range grid")
    elevation_window_deg: float = Field(
        2.0,
        gt=0,
        description="returns up to this far above a contact's direction are compared"
        " (more than the LiDAR's ring spacing, so that every observed direction has one)",
    )
    tolerance_m: float = Field(0.3, ge=0, description="range margin before a point is occluded")
    tolerance_rel: float = Field(
        0.03, ge=0, description="extra range margin per metre of the contact point's range"
    )
    min_range_m: float = Field(
        2.0, ge=0, description="returns nearer than this (the vehicle itself) never occlude"
    )
    roi_margin_m: float = Field(
        1.0, ge=0, description="returns this far beyond the farthest contact are kept as neighbours"
    )
    roi_margin_deg: float = Field(
        2.0, ge=0, description="angular margin around the contacts of the returns examined"
    )


class SegmentsConfig(Section):
    """Growing the wheel strips to the image segments they mostly cover
    (``labeling/segments.py``)."""

    enabled: bool = Field(
        True,
        description="grow positives to their segments (False: the paper's strips alone,"
        " configs/paper.yaml)",
    )
    scale: float = Field(
        70.0, gt=0, description="Felzenszwalb's scale at the reduced size: larger, larger segments"
    )
    sigma: float = Field(0.8, ge=0, description="Gaussian smoothing before segmenting (px)")
    min_size: int = Field(7, ge=1, description="smallest segment at the reduced size (px)")
    downscale: float = Field(
        0.35,
        gt=0,
        le=1,
        description="image size the segments are made at, as a fraction (0.5 took twice the"
        " time of a label's segmentation for 0.024 more recall)",
    )
    min_positive_fraction: float = Field(
        0.3, gt=0, le=1, description="share of a segment's valid pixels that must be positive"
    )
    max_height_m: float = Field(
        0.3, gt=0, description="a return this far above the wheels' ground plane is raised (m)"
    )
    max_raised_share: float = Field(
        0.05, ge=0, le=1, description="share of a segment's LiDAR-hit pixels that may be raised"
    )
    trim_raised_share: float | None = Field(
        0.5,
        gt=0,
        le=1,
        description="a segment whose LiDAR-hit pixels are at least this share raised loses its"
        " strip pixels (the top of a low rock or log the path runs behind); null: keep them",
    )


class GroundConfig(Section):
    """Positives beyond the wheels: segments the LiDAR sees as level ground, of a colour the
    strips' segments have (``labeling/segments.py``, ``grow_to_ground``). Across a meadow the
    strips and the segments they grow into cover a narrow path, and the grass on every side,
    as drivable, stays unlabeled (label recall 0.22 on meadow frames, 0.44 elsewhere)."""

    enabled: bool = Field(
        True, description="grow positives to level segments of the strips' colours"
    )
    tolerance_m: float = Field(
        0.3, gt=0, description="a return this close to the wheel contacts' plane is level (m)"
    )
    row_bands: int = Field(
        8,
        ge=1,
        description="image rows are cut into this many bands and each segment judged per band:"
        " a meadow is one segment from the bumper to the hills, and its near part is ground"
        " whatever its far part is",
    )
    max_range_m: float = Field(
        20.0, gt=0, description="returns farther than this from the LiDAR are not judged (m)"
    )
    min_hits: int = Field(5, ge=3, description="returns a segment needs to be judged")
    min_share: float = Field(
        0.9, gt=0, le=1, description="share of a segment's returns level with the wheels"
    )
    max_slope_deg: float = Field(
        15.0, gt=0, lt=90, description="steepest plane of a segment's returns that is ground"
    )
    max_roughness_m: float = Field(
        0.05, gt=0, description="largest spread (m) of a segment's returns about their plane"
    )
    max_colour_distance: float = Field(
        10.0,
        gt=0,
        description="largest CIELAB distance (8-bit units) of a segment's mean colour from the"
        " nearest mean colour of a segment the strips grew into",
    )
    min_reference_share: float = Field(
        0.05,
        gt=0,
        le=1,
        description="a segment the strips grew into gives its colour only if it holds this"
        " share of the frame's positive pixels",
    )
    max_hue_gap: float = Field(
        0.25,
        gt=0,
        description="largest distance of a segment's rg chromaticity (r, g over r + g + b) from"
        " its reference's, as a share of the reference's own distance from grey: shadowed"
        " dirt and grey gravel are near in CIELAB, far in hue, and rain or haze, which wash"
        " every colour toward grey, shrink the gaps with the hues",
    )
    min_reference_chroma: float = Field(
        0.02,
        ge=0,
        description="a reference colour counts only this far (rg chromaticity) from grey:"
        " on snow, gravel or asphalt the driven ground has no hue that tells it from rock",
    )


class LabelingConfig(Section):
    """Self-supervised PU labels from the vehicle's own future trajectory."""

    horizon: int = Field(100, ge=1, description="future frames per label (paper's alpha)")
    max_seconds: float | None = Field(None, gt=0, description="also stop the future after this")
    max_metres: float | None = Field(None, gt=0, description="also stop after this path length")
    flush_min_future: int = Field(
        10, ge=1, description="at the end of a stream, frames with fewer future poses get no label"
    )
    provisional_horizon: int | None = Field(
        20,
        ge=0,
        description="future frames (20: 2 s at 10 Hz) after which `stream` stores a provisional"
        " label, made the same way and replaced by the full-horizon one once `horizon` frames"
        " exist (0, null or not below `horizon`: off; `label` writes final labels only)",
    )
    stride: int = Field(
        3,
        ge=1,
        description="`stream` LiDAR-labels the frames whose index is a multiple of N (`label`,"
        " and corridor labels of image-only sources: every frame); the frames between still"
        " give their poses to the labels' futures",
    )
    axles: list[Literal["front", "rear"]] = Field(
        ["front", "rear"], min_length=1, description="axles whose wheel contacts are drawn"
    )
    near_m: float = Field(0.5, gt=0, description="camera near plane the strip is clipped at (m)")
    ignore_top: float = Field(0.0, ge=0, lt=1, description="image fraction outside the valid area")
    ignore_bottom: float = Field(0.0, ge=0, lt=1, description="e.g. the vehicle's own hood")
    ignore_left: float = Field(0.0, ge=0, lt=1)
    ignore_right: float = Field(0.0, ge=0, lt=1)
    denoise: DenoiseConfig = DenoiseConfig()
    occlusion: OcclusionConfig = OcclusionConfig()
    segments: SegmentsConfig = SegmentsConfig()
    ground: GroundConfig = GroundConfig()

    @property
    def provisional_frames(self) -> int:
        """The provisional horizon in effect: 0 when off (unset, 0, or not below
        ``horizon``)."""
        frames = self.provisional_horizon or 0
        return frames if frames < self.horizon else 0
