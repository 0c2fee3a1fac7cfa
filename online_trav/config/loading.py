"""Validated configuration: YAML presets plus ``--set dotted.key=value`` overrides.

Every tunable number lives here (DESIGN.md), with the paper's value where it gives one.
The defaults of these models are the CPU preset; ``configs/default.yaml`` spells them out
and a test keeps the two equal.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

log = logging.getLogger(__name__)


def _ordered_range(value: tuple[float, float]) -> tuple[float, float]:
    if not 0 < value[0] <= value[1]:
        raise ValueError(f"needs 0 < low <= high, got {value}")
    return value


PositiveRange = Annotated[tuple[float, float], AfterValidator(_ordered_range)]


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, never silently ignored."""

    # a non-finite number is never a setting: online.lr=1e999 trained to NaN weights
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class KittiConfig(Section):
    rate_hz: float = Field(10.0, gt=0, description="frame rate assumed without timestamps.txt")


class FolderConfig(Section):
    rate_hz: float = Field(15.0, gt=0, description="frame rate of an image folder")
    image_dir: str = Field("val", description="sub-folder with the images ('' = the folder)")
    mask_dir: str = Field("valannot", description="sub-folder with class-id masks, if any")
    traversable_classes: list[int] = Field(
        [3], description="mask class ids that are traversable (CamVid: 3 Road)"
    )
    ignore_classes: list[int] = Field([11], description="mask class ids to ignore (CamVid: 11)")


class RellisConfig(Section):
    rate_hz: float = Field(10.0, gt=0)
    traversable_classes: list[int] = Field(
        [1, 3, 10, 23, 33], description="grass, dirt, asphalt, concrete, mud (paper's rule)"
    )
    non_traversable_classes: list[int] = Field(
        [4, 5, 8, 9, 17, 18, 19, 27, 34],
        description="tree, pole, vehicle, object, person, fence, bush, barrier, rubble",
    )


class RosbagConfig(Section):
    pair_tolerance_s: float = Field(
        0.05, gt=0, description="largest image-to-scan time gap when pairing messages"
    )
    camera_frame: str | None = Field(None, description="tf frame of the camera (default: image)")
    lidar_frame: str | None = Field(None, description="tf frame of the LiDAR (default: cloud)")
    T_cam_lidar: list[list[float]] | None = Field(
        None, description="4x4 extrinsic; overrides /tf_static when given"
    )
    K: list[list[float]] | None = Field(None, description="3x3 camera matrix without CameraInfo")


class SourcesConfig(Section):
    kitti: KittiConfig = KittiConfig()
    folder: FolderConfig = FolderConfig()
    rellis: RellisConfig = RellisConfig()
    rosbag: RosbagConfig = RosbagConfig()


class OdometryConfig(Section):
    """KISS-ICP settings (names as in kiss_icp's own config) and our plausibility check."""

    voxel_size: float | None = Field(
        None, description="map voxel size in metres (None: max_range / 100, KISS-ICP's rule)"
    )
    max_range: float = Field(100.0, gt=0)
    min_range: float = Field(0.0, ge=0)
    max_points_per_voxel: int = Field(20, gt=0)
    convergence_criterion: float = Field(
        5e-3,
        gt=0,
        description="ICP stops when a step moves less than this (KISS-ICP: 1e-4); 5e-3 against"
        " 1e-3, one thread: a KITTI scan 31 against 58 ms (end pose 2 cm apart after 7.6 m),"
        " the pre-rendered unpaved drive's end error 0.36 against 0.35 m after 90 m",
    )
    max_num_threads: int = Field(
        0, ge=0, description="threads of KISS-ICP's registration (0: every core)"
    )
    deskew: bool = Field(True, description="deskew scans that carry per-point times")
    max_speed_mps: float = Field(
        40.0, gt=0, description="a step faster than this is reported as an implausible jump"
    )
    max_turn_rate_dps: float = Field(
        180.0, gt=0, description="a turn faster than this (deg/s) is reported as a jump"
    )


class VehicleConfig(Section):
    """Wheel geometry relative to the LiDAR (x forward, y left, z up), shared by the synthetic
    vehicle and the labeler so that labels match what the world renders."""

    track_width: float = Field(1.6, gt=0, description="distance between left and right wheels (m)")
    front_axle_x: float = Field(1.2, description="front axle position along x from the LiDAR (m)")
    rear_axle_x: float = Field(-1.5, description="rear axle position along x from the LiDAR (m)")
    ground_z: float = Field(-1.73, lt=0, description="wheel-ground contact height below LiDAR (m)")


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


IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]


class ModelConfig(Section):
    """PSPNet encoder, FastFlow, heads and losses (DESIGN.md; paper values where given)."""

    backbone: Literal["resnet18", "resnet34", "resnet50"] = Field(
        "resnet18", description="ResNet trunk (paper: resnet50; resnet18 is the CPU preset)"
    )
    weights: str | None = Field(
        None,
        description="local torchvision ResNet state_dict to start from (never downloaded;"
        " needs width 1, configs/full_width.yaml)",
    )
    output_stride: Literal[8, 16, 32] = Field(
        16, description="backbone stride, reached by dilating layer3/layer4 (PSPNet: 8)"
    )
    width: float = Field(
        0.5,
        gt=0,
        le=4,
        description="channel multiplier of the trunk's stages (torchvision's files need 1;"
        " configs/full_width.yaml). 0.5 scores a 192 x 512 frame in half the time of 1 (72"
        " against 146 ms, one thread) and trains twice as fast; unpaved seed 1 after 30"
        " epochs: AUROC 0.844 and 0.849 (two seeds) against 0.857",
    )
    image_height: int = Field(
        112,
        gt=0,
        description="images are resized to this height (aspect kept) to learn and score",
    )
    pixel_mean: list[float] = Field(IMAGENET_MEAN, description="input normalisation (ImageNet)")
    pixel_std: list[float] = Field(IMAGENET_STD, description="input normalisation (ImageNet)")
    feature_dim: int = Field(128, gt=1, description="per-pixel feature size d (paper: 128)")
    pyramid_bins: list[int] = Field(
        [1, 2, 3, 6],
        description="PSPNet pooling bins (paper); [3, 6], without the context every cell"
        " shares, scored unpaved seed 1 alike (AUROC 0.873 against 0.879, 30 epochs)",
    )
    pyramid_channels: int = Field(128, gt=0, description="channels of each pyramid branch")
    flow: Literal["fastflow", "realnvp", "mlp"] = Field(
        "fastflow",
        description="'realnvp' (per-pixel couplings) and 'mlp' are the paper's ablations"
        " 'Real-NVP instead of FastFlow' and 'MLP instead of flow'",
    )
    flow_blocks: int = Field(8, gt=0, description="coupling blocks (paper: 8)")
    flow_hidden_ratio: float = Field(1.0, gt=0, description="subnet width / d (FastFlow: 1.0)")
    flow_clamp: float = Field(2.0, gt=0, description="soft clamp of log-scales (FastFlow: 2.0)")
    flow_seed: int = Field(0, description="seed of the fixed channel permutations")
    centres: int = Field(
        1,
        ge=1,
        description="traversable centres C_p; p takes the nearest (paper: 1). On a trained"
        " unpaved encoder, heads only, 4 centres scored seed 1 at AUROC 0.871 against one's"
        " 0.853 (16: 0.857); trained from scratch with 4, 30 epochs: 0.864 / AP 0.634 against"
        " 0.879 / 0.719",
    )
    prototypes: int = Field(256, gt=1, description="K prototypes for unlabeled pixels (paper)")
    readout: Literal["centre", "positives", "contrast"] = Field(
        "positives",
        description="how a cell's flow vector z becomes its score: 'centre' (the paper: p,"
        " the cosine to C_p, which the within-row ranking trains), 'positives' (mean cosine to"
        " its bank_k most similar remembered positive cells: offline the label set's, online"
        " those of recent head steps), 'contrast' (that minus the same to unlabeled cells)."
        " Measured in docs/design.md ('What the score knows')",
    )
    bank_size: int = Field(
        4096, gt=0, description="cells each readout bank remembers (first in, first out)"
    )
    bank_k: int = Field(5, gt=0, description="nearest remembered cells a bank readout averages")
    cluster_on: Literal["flow", "encoder"] = Field(
        "flow",
        description="features the prototypes cluster: flow z (spreads unlabeled pixels"
        " away from C_p) or encoder f",
    )
    prototype_temperature: float = Field(0.1, gt=0, description="softmax temperature (SwAV)")
    sinkhorn_iterations: int = Field(3, gt=0, description="Sinkhorn-Knopp iterations (paper)")
    sinkhorn_epsilon: float = Field(0.05, gt=0, description="Sinkhorn entropy weight (SwAV)")
    logdet_weight: float = Field(
        0.01, ge=0, description="weight of the per-dimension log|det J| term in L_OCC"
    )
    unlabeled_loss: bool = Field(True, description="False: ablation 'without unlabeled pixels'")
    row_rank_weight: float = Field(
        1.0,
        ge=0.0,
        description="weight of the within-row PU ranking loss: each positive cell's p ranked"
        " above the unlabeled cells of the same row (0: the paper's objective,"
        " configs/paper.yaml; off for corridor labels, see for_labeler)",
    )
    row_rank_temperature: float = Field(
        0.1, gt=0.0, description="scale of the score differences in the ranking loss"
    )
    view_loss: Literal["contrastive", "reconstruction", "none"] = Field(
        "contrastive", description="third loss; 'reconstruction' and 'none' are ablations"
    )
    contrastive_hidden: int = Field(128, gt=0, description="hidden width of the view MLP")
    contrastive_dim: int = Field(128, gt=0, description="embedding size of the view head")
    contrastive_temperature: float = Field(0.1, gt=0, description="NT-Xent temperature (paper)")
    method: Literal["ours", "realnvp", "autoencoder"] = Field(
        "ours",
        description="ours: the paper's model. Baselines, offline only: realnvp (after"
        " Wellhausen et al. 2020: a per-pixel Real-NVP density of positive pixels on an"
        " encoder trained by the contrastive loss alone, no labels reach it); autoencoder"
        " (after Schmid et al. 2022: the encoder and a decoder reconstruct the image,"
        " trained on positive pixels only; the score falls with the reconstruction error)",
    )


class AugmentConfig(Section):
    """Per-view augmentations; geometric ones move the PU mask too (DESIGN.md).

    Colour is kept milder than SimCLR's: L_OCC is taken on the augmented views, so strong
    hue, saturation and grayscale changes teach the model that dirt may be grey or beige,
    which is what rock fields and tall grass look like (synthetic unpaved after 222 steps:
    AUROC 0.851 with SimCLR's colour, 0.897 with these)."""

    crop_size: int = Field(
        112,
        gt=0,
        description="square random crop (paper: 256); 80 (crops that also move vertically)"
        " gave unpaved seed-1 AUROC 0.776 against 0.879, 30 epochs on the two-material route",
    )
    scale: PositiveRange = Field(
        (1.0, 1.0),
        description="each image is first resized by a factor drawn from this range, so"
        " that crops of an enlarged image also move vertically and objects change size;"
        " [1.0, 1.6] gave unpaved seed-1 AUROC 0.859 / AP 0.665 against 0.879 / 0.719"
        " (30 epochs, two-material route)",
    )
    flip_p: float = Field(0.5, ge=0, le=1, description="horizontal flip probability")
    brightness: float = Field(0.4, ge=0, description="colour jitter strength (SimCLR: 0.8*0.5)")
    contrast: float = Field(0.4, ge=0, description="colour jitter strength (SimCLR)")
    saturation: float = Field(0.2, ge=0, description="colour jitter strength (SimCLR: 0.4)")
    hue: float = Field(
        0.02, ge=0, le=0.5, description="hue shift as a fraction of a turn (SimCLR: 0.1)"
    )
    jitter_p: float = Field(0.8, ge=0, le=1, description="colour jitter probability (SimCLR)")
    grayscale_p: float = Field(0.0, ge=0, le=1, description="grayscale probability (SimCLR: 0.2)")
    blur_p: float = Field(0.5, ge=0, le=1, description="Gaussian blur probability (SimCLR)")
    blur_sigma: list[float] = Field([0.1, 2.0], description="blur sigma range in px (SimCLR)")
    rotation_deg: float = Field(10.0, ge=0, description="largest rotation either way")
    perspective_p: float = Field(0.5, ge=0, le=1, description="random perspective probability")
    perspective_scale: float = Field(
        0.2, ge=0, lt=1, description="corner displacement / size (torchvision default 0.5)"
    )


class TrainConfig(Section):
    """Offline training (paper: 60 epochs, batch 64, Adam lr 1e-3, polynomial decay)."""

    epochs: int = Field(
        30,
        gt=0,
        description="passes over the label set (paper: 60); 30 x 70 frames / batch 8 = 270"
        " steps, about 25 min on 2 shared CPU cores",
    )
    batch_size: int = Field(8, gt=0, description="images per step, two views each (paper: 64)")
    lr: float = Field(1e-3, gt=0, description="Adam learning rate (paper: 1e-3)")
    weight_decay: float = Field(0.0, ge=0, description="Adam weight decay")
    poly_power: float = Field(0.9, ge=0, description="lr * (1 - step/total)^power (PSPNet: 0.9)")
    max_minutes: float | None = Field(
        30.0, gt=0, description="wall-clock budget; ends cleanly with a checkpoint"
    )
    workers: int = Field(0, ge=0, description="DataLoader worker processes")
    threads: int | None = Field(None, gt=0, description="torch CPU threads (None: torch's)")
    seed: int = Field(0, description="seed of initialisation, sampling and augmentation")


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


class EvalConfig(Section):
    bins: int = Field(100000, gt=1, description="score histogram bins of the streaming metrics")
    row_bins: int = Field(
        1000,
        gt=1,
        description="score bins per image row of the within-row AUROC's histograms (memory:"
        " rows x row_bins x 2 counts)",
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
        100.0, gt=0, description="Felzenszwalb's scale at the reduced size: larger, larger segments"
    )
    sigma: float = Field(0.8, ge=0, description="Gaussian smoothing before segmenting (px)")
    min_size: int = Field(15, ge=1, description="smallest segment at the reduced size (px)")
    downscale: float = Field(
        0.5, gt=0, le=1, description="image size the segments are made at, as a fraction"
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
        " label of a frame, made the same way from that shorter future; the full-horizon label"
        " replaces it in the replay memory once `horizon` frames exist. 0 or null: off (labels"
        " only after `horizon`), as is any value not below `horizon`; `label` writes final"
        " labels only",
    )
    stride: int = Field(
        2,
        ge=1,
        description="`stream` LiDAR-labels the frames whose index is a multiple of N (corridor"
        " labels of image-only sources: every frame); the frames between still give their"
        " poses to the labels' futures. Consecutive frames at 10"
        " Hz are near duplicates, and each label costs the stream's foreground labeling and"
        " a replay insert (`label` labels every frame)",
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

    @property
    def provisional_frames(self) -> int:
        """The provisional horizon in effect: 0 when off (unset, 0, or not below
        ``horizon``)."""
        frames = self.provisional_horizon or 0
        return frames if frames < self.horizon else 0


class SynthMaterialConfig(Section):
    """Look and LiDAR response of one material (colour is linear RGB in [0, 1])."""

    color: tuple[float, float, float]
    texture_contrast: float = Field(0.3, ge=0, description="albedo variation of the noise")
    texture_scale_m: float = Field(0.6, gt=0, description="wavelength of the texture noise")
    reflectivity: float = Field(0.3, ge=0, le=1, description="LiDAR intensity at normal incidence")
    specular: float = Field(0.0, ge=0, le=1, description="share of sky colour it reflects")


def _materials() -> dict[str, SynthMaterialConfig]:
    m = SynthMaterialConfig
    return {
        "dirt": m(color=(0.42, 0.32, 0.22), texture_contrast=0.35, reflectivity=0.25),
        "asphalt": m(color=(0.2, 0.2, 0.21), texture_contrast=0.15, reflectivity=0.12),
        "grass": m(color=(0.28, 0.42, 0.15), texture_contrast=0.3, reflectivity=0.45),
        "tall_grass": m(
            color=(0.5, 0.48, 0.22), texture_contrast=0.6, texture_scale_m=0.25, reflectivity=0.4
        ),
        "water": m(
            color=(0.06, 0.09, 0.1),
            texture_contrast=0.1,
            texture_scale_m=2.0,
            reflectivity=0.02,
            specular=0.5,
        ),
        "rocks": m(
            color=(0.3, 0.29, 0.27), texture_contrast=0.6, texture_scale_m=0.3, reflectivity=0.35
        ),
        "bark": m(
            color=(0.25, 0.17, 0.11), texture_contrast=0.4, texture_scale_m=0.2, reflectivity=0.3
        ),
        "foliage": m(
            color=(0.12, 0.28, 0.09), texture_contrast=0.6, texture_scale_m=0.4, reflectivity=0.5
        ),
        "stone": m(
            color=(0.5, 0.48, 0.45), texture_contrast=0.35, texture_scale_m=0.3, reflectivity=0.35
        ),
        "bush": m(
            color=(0.18, 0.33, 0.1), texture_contrast=0.55, texture_scale_m=0.3, reflectivity=0.45
        ),
        "metal": m(color=(0.55, 0.55, 0.57), texture_contrast=0.1, reflectivity=0.7),
        "wood": m(
            color=(0.45, 0.32, 0.2), texture_contrast=0.3, texture_scale_m=0.15, reflectivity=0.3
        ),
        "car": m(color=(0.55, 0.08, 0.07), texture_contrast=0.05, reflectivity=0.8, specular=0.2),
        "concrete": m(color=(0.62, 0.6, 0.56), texture_contrast=0.2, reflectivity=0.4),
    }


class SynthPresetConfig(Section):
    """One condition of the synthetic world: what the ground is made of and how it looks."""

    surfaces: list[Literal["dirt", "asphalt", "grass"]] = Field(
        ["dirt", "grass"],
        min_length=1,
        description="trail materials, taken in turn stretch by stretch (grass: a two-track)",
    )
    obstacle_mix: dict[str, float] = Field(
        default_factory=lambda: {"tree": 4, "rock": 3, "bush": 3, "pole": 1, "fence": 1},
        description="relative frequency of each obstacle kind",
    )
    palette: dict[str, tuple[float, float, float]] = Field(
        default_factory=dict, description="material colours that differ from synthetic.materials"
    )
    sun_elevation_deg: float = Field(40.0, ge=-90, le=90)
    sun_azimuth_deg: float = Field(30.0, description="direction the sunlight comes from")
    sun_intensity: float = Field(1.0, ge=0)
    ambient: float = Field(0.35, ge=0, description="sky light on a surface facing up")
    sky_zenith: tuple[float, float, float] = (0.25, 0.45, 0.85)
    sky_horizon: tuple[float, float, float] = (0.7, 0.8, 0.92)
    haze: tuple[float, float, float] = Field((0.7, 0.78, 0.88), description="colour of far haze")
    visibility_m: float = Field(250.0, gt=0, description="distance where haze reaches 63%")
    exposure: float = Field(1.0, gt=0, description="gain before tone mapping")
    wetness: float = Field(0.0, ge=0, le=1, description="darkens albedo, adds sky reflection")
    headlights: float = Field(0.0, ge=0, description="headlight strength (0: off)")
    sensor_noise: float = Field(0.0, ge=0, description="std of image noise in [0, 1] units")
    lens_drops: int = Field(0, ge=0, description="water drops on the lens")
    flakes: int = Field(0, ge=0, description="falling flakes or streaks drawn in the image")
    flake_color: tuple[float, float, float] = (0.95, 0.95, 0.97)
    flake_size_px: int = Field(1, ge=1, description="radius of a flake (thickness of a streak)")
    flake_length_px: int = Field(0, ge=0, description="streak length (0: round flakes)")
    flake_slant: float = Field(0.2, description="sideways run of a streak per pixel of length")
    flake_opacity: tuple[float, float] = (0.3, 1.0)
    lens_drop_blur_px: float = Field(2.0, gt=0, description="blur of the view through a drop")
    lens_drop_radius_px: tuple[float, float] = (6.0, 16.0)
    lens_drop_life_frames: int = Field(40, gt=0, description="frames a lens drop stays")
    lens_drop_refraction: float = Field(
        0.6, ge=0, description="how far a drop inverts the view behind it"
    )
    airborne_fraction: float = Field(
        0.0, ge=0, le=0.1, description="LiDAR beams returned by snow or rain in the air"
    )
    lidar_dropout: float = Field(0.0, ge=0, lt=1, description="beams lost at random")
    intensity_scale: float = Field(1.0, ge=0, description="LiDAR intensity factor (wet: lower)")


def _presets() -> dict[str, SynthPresetConfig]:
    p = SynthPresetConfig
    return {
        "paved": p(
            surfaces=["asphalt", "grass"],
            obstacle_mix={"tree": 2, "pole": 2, "car": 3, "wall": 2, "bush": 2, "fence": 1},
            palette={"grass": (0.2, 0.45, 0.12), "tall_grass": (0.18, 0.3, 0.1)},
            sun_elevation_deg=55.0,
            sky_zenith=(0.15, 0.35, 0.9),
            sky_horizon=(0.6, 0.75, 0.95),
            visibility_m=400.0,
            exposure=1.05,
        ),
        "unpaved": p(),
        "snowy": p(
            palette={
                "dirt": (0.55, 0.52, 0.5),
                "grass": (0.88, 0.9, 0.93),
                "tall_grass": (0.72, 0.74, 0.76),
                "rocks": (0.6, 0.6, 0.62),
                "foliage": (0.35, 0.42, 0.38),
                "bush": (0.7, 0.74, 0.74),
                "water": (0.3, 0.36, 0.42),
            },
            sun_elevation_deg=20.0,
            sun_intensity=0.6,
            ambient=0.55,
            sky_zenith=(0.62, 0.66, 0.72),
            sky_horizon=(0.85, 0.86, 0.88),
            haze=(0.85, 0.86, 0.88),
            visibility_m=90.0,
            exposure=1.0,
            flakes=250,
            airborne_fraction=0.02,
            lidar_dropout=0.02,
        ),
        "rainy": p(
            palette={"dirt": (0.3, 0.22, 0.15), "grass": (0.2, 0.3, 0.12)},
            sun_elevation_deg=50.0,
            sun_intensity=0.15,
            ambient=0.45,
            sky_zenith=(0.36, 0.38, 0.42),
            sky_horizon=(0.5, 0.52, 0.55),
            haze=(0.45, 0.47, 0.5),
            visibility_m=120.0,
            exposure=0.9,
            wetness=0.35,
            lens_drops=14,
            flakes=120,
            flake_color=(0.7, 0.72, 0.76),
            flake_length_px=9,
            airborne_fraction=0.01,
            lidar_dropout=0.05,
            intensity_scale=0.7,
        ),
        "night": p(
            sun_elevation_deg=30.0,
            sun_intensity=0.0,
            ambient=0.02,
            sky_zenith=(0.005, 0.007, 0.02),
            sky_horizon=(0.02, 0.025, 0.04),
            haze=(0.01, 0.012, 0.02),
            visibility_m=150.0,
            exposure=1.4,
            headlights=20.0,
            sensor_noise=0.025,
        ),
    }


class SynthTerrainConfig(Section):
    """Heightfield built in square tiles; only a window of tiles around the vehicle exists."""

    tile_size_m: float = Field(32.0, gt=0)
    grid_step_m: float = Field(0.5, gt=0, description="heightfield vertex spacing")
    raster_step_m: float = Field(0.25, gt=0, description="resolution of the material map")
    window_tiles: int = Field(7, ge=3, description="tiles per side of the live window (odd)")
    hill_m: float = Field(3.0, ge=0, description="amplitude of the large hills")
    hill_wavelength_m: float = Field(70.0, gt=0)
    bump_m: float = Field(0.35, ge=0, description="amplitude of small undulations")
    bump_wavelength_m: float = Field(7.0, gt=0)
    octaves: int = Field(3, ge=1)


class SynthTrailConfig(Section):
    """The winding trail: a centreline of bounded heading, graded to a smooth profile."""

    half_width_m: float = Field(1.9, gt=0)
    bank_m: float = Field(2.5, gt=0, description="distance over which the grade meets terrain")
    grade_smoothing_m: float = Field(12.0, gt=0, description="std of the profile's smoothing")
    grade_follow: float = Field(
        0.8, ge=0, le=1, description="how much the trail follows the hills (1: fully)"
    )
    max_heading_deg: float = Field(55.0, gt=0, lt=90, description="largest turn off the mean")
    bend_wavelength_m: float = Field(60.0, gt=0)
    sample_step_m: float = Field(0.25, gt=0)
    behind_m: float = Field(150.0, ge=0, description="trail drawn behind the start")
    ahead_m: float = Field(200.0, ge=0, description="trail drawn beyond the last frame")
    stretch_m: PositiveRange = Field(
        (10.0, 22.0), description="length range of one stretch of one trail material"
    )
    rut_darkening: float = Field(0.3, ge=0, le=1, description="albedo loss in the wheel ruts")
    rut_width_m: float = Field(0.35, gt=0)


class SynthGroundConfig(Section):
    """Where the ground beside the trail is grass, tall grass, water or rocks."""

    shoulder_m: float = Field(3.0, ge=0, description="band beside the trail that is mostly rough")
    shoulder_bias: float = Field(0.35, ge=0, le=1, description="extra roughness in the shoulder")
    patch_wavelength_m: float = Field(9.0, gt=0)
    rough_threshold: float = Field(0.55, ge=0, le=1, description="noise above this: not grass")
    patch_edge: float = Field(0.04, gt=0, description="noise span of a patch's sloped border")
    kind_wavelength_m: float = Field(10.0, gt=0, description="size of water / rock / grass zones")
    water_share: float = Field(0.2, ge=0, le=1, description="share of rough ground that is water")
    rocks_share: float = Field(0.3, ge=0, le=1, description="share of rough ground that is rock")
    tall_grass_m: float = Field(0.6, ge=0, description="height of tall grass and brush")
    water_depth_m: float = Field(0.3, ge=0)
    rock_roughness_m: float = Field(0.3, ge=0)
    rock_wavelength_m: float = Field(1.2, gt=0)
    max_slope_deg: float = Field(22.0, gt=0, lt=90, description="steeper ground: non-traversable")


class SynthObstacleConfig(Section):
    """Obstacle placement (per tile and along the trail edge) and sizes (min, max)."""

    scatter_per_100m2: float = Field(1.6, ge=0)
    clearance_m: float = Field(0.6, ge=0, description="scattered obstacles keep off the trail")
    edge_spacing_m: float = Field(6.0, gt=0, description="mean gap of obstacles at the edge")
    edge_probability: float = Field(0.7, ge=0, le=1)
    inside_bend_probability: float = Field(0.8, ge=0, le=1)
    edge_gap_m: tuple[float, float] = Field((0.3, 1.2), description="gap to the trail's edge")
    tree_height_m: tuple[float, float] = (4.0, 11.0)
    trunk_radius_m: tuple[float, float] = (0.12, 0.35)
    canopy_radius_m: tuple[float, float] = (1.0, 2.6)
    rock_size_m: tuple[float, float] = (0.3, 1.3)
    bush_size_m: tuple[float, float] = (0.5, 1.4)
    pole_height_m: tuple[float, float] = (2.0, 5.0)
    pole_radius_m: float = Field(0.08, gt=0)
    fence_length_m: tuple[float, float] = (6.0, 16.0)
    fence_height_m: float = Field(1.1, gt=0)
    fence_post_spacing_m: float = Field(2.0, gt=0)
    car_size_m: tuple[float, float, float] = (4.3, 1.8, 1.5)
    wall_length_m: tuple[float, float] = (6.0, 18.0)
    wall_height_m: tuple[float, float] = (1.2, 3.0)
    wall_thickness_m: float = Field(0.3, gt=0)
    conifer_share: float = Field(0.5, ge=0, le=1, description="share of trees that are conifers")
    segments: int = Field(10, ge=3, description="facets around round shapes")
    jitter: float = Field(0.25, ge=0, description="relative shape noise of rocks and bushes")


class SynthCameraConfig(Section):
    height: int = Field(192, gt=0)
    width: int = Field(512, gt=0)
    hfov_deg: float = Field(90.0, gt=0, lt=170)
    position_m: tuple[float, float, float] = Field(
        (0.3, 0.0, -0.15), description="camera centre in the LiDAR frame (x fwd, y left, z up)"
    )
    pitch_deg: float = Field(6.0, description="downward tilt of the optical axis")
    shadows: bool = Field(True, description="cast shadow rays toward the sun")
    shadow_bias_m: float = Field(0.02, gt=0, description="shadow rays start this far off")
    gamma: float = Field(1.8, gt=0)


class SynthLidarConfig(Section):
    beams: int = Field(32, gt=0)
    azimuth_steps: int = Field(1024, gt=0)
    fov_up_deg: float = Field(10.0)
    fov_down_deg: float = Field(-30.0)
    max_range_m: float = Field(100.0, gt=0)
    min_range_m: float = Field(0.5, ge=0)
    range_noise_m: float = Field(0.02, ge=0)
    intensity_noise: float = Field(0.03, ge=0)
    sweep_s: float = Field(0.1, gt=0, description="one revolution; points carry times in it")
    water_dropout: float = Field(0.9, ge=0, le=1, description="beams lost on water (specular)")
    airborne_range_m: tuple[float, float] = (1.0, 10.0)
    airborne_intensity: float = Field(0.05, ge=0, le=1)


class SynthHeadlightConfig(Section):
    position_m: tuple[float, float, float] = Field(
        (1.9, 0.7, -1.0), description="left lamp in the LiDAR frame; the right one is mirrored"
    )
    pitch_deg: float = Field(3.0, description="downward aim")
    cone_deg: float = Field(45.0, gt=0, lt=90, description="half angle of the beam")


class SyntheticConfig(Section):
    """The procedural world of `synthetic:` sources (presets, world, sensors)."""

    seed: int = Field(0, description="world seed when the spec gives none")
    frames: int = Field(2000, gt=0, description="frames per condition when the spec has no @N")
    rate_hz: float = Field(10.0, gt=0)
    speed_mps: float = Field(3.0, gt=0)
    traversable: list[str] = Field(
        ["dirt", "asphalt", "grass"], description="ground materials that are traversable"
    )
    edge_ignore_px: int = Field(1, ge=0, description="mask band at class borders set to 255")
    materials: dict[str, SynthMaterialConfig] = Field(default_factory=_materials)
    presets: dict[str, SynthPresetConfig] = Field(default_factory=_presets)
    terrain: SynthTerrainConfig = SynthTerrainConfig()
    trail: SynthTrailConfig = SynthTrailConfig()
    ground: SynthGroundConfig = SynthGroundConfig()
    obstacles: SynthObstacleConfig = SynthObstacleConfig()
    camera: SynthCameraConfig = SynthCameraConfig()
    lidar: SynthLidarConfig = SynthLidarConfig()
    headlights: SynthHeadlightConfig = SynthHeadlightConfig()


class ReplayConfig(Section):
    """The replay memory of online learning (a SQLite file in the run folder)."""

    capacity_frames: int = Field(600, gt=0, description="frames kept at most")
    capacity_mb: float = Field(512.0, gt=0, description="PNG bytes kept at most (MiB)")
    policy: Literal["fifo", "reservoir"] = Field(
        "reservoir", description="insertion: fifo keeps the newest, reservoir a uniform sample"
    )
    recent_ratio: float = Field(
        0.5, ge=0, le=1, description="share of each batch drawn from the newest frames"
    )
    recent_window: int = Field(40, gt=0, description="how many newest frames count as recent")
    seed: int = Field(0, description="seed of insertion and sampling draws")


class OnlineConfig(Section):
    """Background trainer and predictor of `online-trav stream`."""

    adapt: Literal["two_speed", "heads", "full"] = Field(
        "two_speed",
        description="what online learning updates: two_speed (heads on cached features"
        " often, the whole network on images seldom), heads (encoder frozen), full (every"
        " step the whole network)",
    )
    min_frames: int = Field(8, gt=0, description="replay frames before training starts")
    batch_size: int = Field(
        4, gt=0, description="images per encoder (whole-network) step (two views each)"
    )
    lr: float = Field(1e-3, gt=0, description="Adam learning rate (paper: 1e-3)")
    head_batch_size: int = Field(8, gt=0, description="cached frames per head step")
    head_lr: float = Field(
        1e-3, gt=0, description="Adam learning rate of the heads in two_speed and heads (full: lr)"
    )
    warm_start_lr_scale: float = Field(
        0.1,
        gt=0,
        le=1,
        description="--init multiplies lr and head_lr by this: a trained network is fine-tuned,"
        " not relearned (at 1e-3 the encoder steps took a warm start below its frozen self)",
    )
    head_cluster_into_flow: Literal["auto", "always", "never"] = Field(
        "auto",
        description="head steps: let L_CE's gradient reach the flow (always, as in"
        " whole-network steps) or train only the prototypes with it (never); auto: always"
        " from scratch, never with --init. From scratch it is what shapes z (heads on a"
        " random encoder: seed-1 AUROC 0.92 after 100 steps, 0.84 without); on a trained"
        " flow it re-fits z to the prototypes (0.917 to 0.882 in 400 steps, 0.929 without)",
    )
    head_logdet_cap: float | None = Field(
        1.0,
        gt=0,
        description="head steps reward the per-dimension log|det J| of positive cells only"
        " up to this (None: no bound); unbounded, it grew without end and the heads drifted"
        " (caps 1.0 to 2.5 measured alike)",
    )
    freeze_batchnorm: bool = Field(
        True,
        description="two_speed: encoder steps normalise with the BatchNorm running"
        " statistics and leave them as they are, since every re-estimate from a few images"
        " moved the features the cached ones were made with (from scratch, last-100 AUROC"
        " 0.784 to 0.858; warm start, whole schedule 0.839 to 0.854). full keeps training"
        " them: frozen there, the warm start's segment tails fell from 0.894/0.864/0.879 to"
        " 0.843/0.816/0.748",
    )
    encoder_share: float = Field(
        0.25,
        ge=0,
        le=1,
        description="two_speed, background trainer: share of its time spent on encoder steps",
    )
    lockstep_encoder: float = Field(
        0.05,
        ge=0,
        description="two_speed with --lockstep: encoder steps per frame (fractions"
        " accumulate)",
    )
    feature_max_age: int = Field(
        10,
        ge=0,
        description="cached features more than this many encoder steps behind the scoring"
        " model are not trained on until refreshed",
    )
    refresh_per_encoder_step: int = Field(
        2, ge=0, description="stale or missing cached features re-encoded after each encoder step"
    )
    average_decay: float = Field(
        0.95,
        ge=0,
        lt=1,
        description="the predictor scores with this moving average of the weights (0: off)",
    )
    snapshot_every_steps: int = Field(
        5, gt=0, description="publish weights every N head steps (full: encoder steps)"
    )
    snapshot_every_s: float = Field(5.0, gt=0, description="or at least every T seconds")
    checkpoint_every_s: float = Field(
        10.0,
        gt=0,
        description="write a checkpoint this often: a kill loses the steps since the last one"
        " (tools/kill_test.py, five kills in 300 frames: tail AUROC 0.12 below an"
        " uninterrupted run at 60 s, since most sessions died before their first checkpoint)",
    )
    max_nonfinite_steps: int = Field(
        5,
        ge=1,
        description="training steps in a row skipped for a non-finite loss, gradient or"
        " weight before online learning stops (the stream goes on with the last good weights)",
    )
    max_update_ratio: float = Field(
        100.0,
        gt=0,
        description="a step that moves a weight tensor by more than this many times its norm"
        " (plus 1) diverged: it is skipped like a non-finite one",
    )
    guard_frames: int = Field(
        8,
        ge=0,
        description="the publishing guard: the newest N labeled frames are held out of"
        " training, and an update is published only if it scores them no worse than the"
        " weights that score now (PU AUROC of labeled against unlabeled cells); 0 publishes"
        " every update",
    )
    warm_start_pull: float = Field(
        0.0,
        ge=0,
        lt=1,
        description="after a warm start (--init), each step moves the trained weights this"
        " fraction of the way back to the warm start's (L2-SP in decoupled form; 0: off), so a"
        " long run on its own labels cannot wander far from the model it began with",
    )
    guard_anchor: bool = Field(
        True,
        description="after a warm start (--init), a candidate must also score the held-out"
        " frames no worse than the warm start's weights: without, a long run drifted by"
        " updates each within the tolerance",
    )
    guard_tolerance: float = Field(
        0.01,
        ge=0,
        description="the guard rejects a candidate whose PU figure on the held-out frames is"
        " more than this below the published weights' (0 also rejects the many candidates"
        " that only noise puts below, and slows learning)",
    )
    lockstep: float | None = Field(
        None,
        ge=0,
        description="reproducible mode: steps per frame taken in the foreground, head steps"
        " (two_speed, heads) or whole-network steps (full); fractions accumulate",
    )
    trainer_threads: int = Field(1, gt=0, description="torch threads of the trainer")
    trainer_nice: Annotated[int, Field(ge=0, le=19)] | Literal["auto"] = Field(
        "auto",
        description="Linux: the trainer thread runs this much nicer (0 to 19) than the rest,"
        " so it takes only the time the predictor and the bookkeeping leave; auto: 19 with"
        " --realtime, where a frame must not wait for a step, else 0 (19 starves the"
        " trainer in a stream that runs as fast as it can)",
    )
    background_nice: Annotated[int, Field(ge=0, le=19)] | Literal["auto"] = Field(
        "auto",
        description="Linux: the odometry process and the bookkeeping and reader threads run"
        " this much nicer than the predictor; they can fall behind by a few frames, a score"
        " cannot. auto: 10 with --realtime, else 0. Foreground p95 in real time: the shared"
        " KITTI drive, learning from scratch, 84, 84, 89 ms at 5 against 87, 94, 100 at 0;"
        " with a trained model (full bank) frozen, 99, 87, 89 at 10 against 146, 94, 93 at 5;"
        " the pre-rendered unpaved drive, learning, 73, 78 at 10 against 87, 96 at 5",
    )
    device: str = Field(
        "auto",
        pattern=r"^(auto|cpu|cuda(:\d+)?)$",
        description="predictor and trainer: auto (the GPU when torch sees one), cpu or"
        " cuda[:N] (an error without one, never a silent fall back)",
    )
    foreground_threads: int = Field(1, gt=0, description="torch threads of the predictor")
    traced_predictor: bool = Field(
        True,
        description="the predictor runs the encoder and flow as one TorchScript graph, traced"
        " once on the first frame (about 1 s) and reloaded at each snapshot: an eager score"
        " takes the GIL back after each operator, and beside the threads of the trainer,"
        " the bookkeeping and the reader it waited for it (one score beside a thread running"
        " plain Python: 1476 ms eager, 68 ms traced; 61 and 45 alone)",
    )
    background_bookkeeping: bool | Literal["auto"] = Field(
        "auto",
        description="odometry, labeling, replay inserts and the viewer run on a thread of"
        " their own, off the path from frame to score (lockstep runs keep them inline); auto:"
        " on with --realtime (on the shared KITTI drive 37 of 78 frames scored in real"
        " time, 7 inline), off otherwise, since a stream that runs as fast as it can gives"
        " the trainer more time inline (the README's main command took 164 head steps"
        " inline, tail AUROC 0.872, and 91, 0.821, with it and read_ahead on)",
    )
    read_ahead: Annotated[int, Field(ge=0)] | Literal["auto"] = Field(
        "auto",
        description="frames a reader thread decodes ahead of the predictor (0: inline); auto:"
        " 4 with --realtime, where a KITTI frame takes 40 ms to read, else 0 (rendering the"
        " synthetic world ahead took the trainer's time: main command 85 head steps, tail"
        " AUROC 0.812, against 164 and 0.872 inline)",
    )
    bookkeeping_queue: int = Field(
        20, gt=0, description="frames the bookkeeping thread may fall behind before push waits"
    )
    realtime_stale_s: float = Field(
        0.15, gt=0, description="--realtime: a frame this far behind the clock is not scored"
    )
    eval_window: int = Field(50, gt=1, description="frames of the running prequential metrics")
    eval_window_bins: int = Field(1000, gt=1, description="score bins of per-frame histograms")
    eval_window_row_bins: int = Field(
        50,
        gt=1,
        description="score bins per row of the per-frame histograms behind the running and"
        " tail within-row AUROC (memory: max(eval_window, eval_tail) x rows x bins x 2"
        " counts, 7.7 MB at 192 rows; pairs in one bin count half: a model at 0.657 with"
        " 1000 bins got 0.651 with 50)",
    )
    eval_tail: int = Field(100, gt=0, description="last frames of a segment reported apart")
    eval_save_every: int = Field(
        50,
        ge=0,
        description="frames between two saves of the prequential counts (RUN/prequential.npz,"
        " 20 MB and 70 ms a condition), so that a killed run resumes its figures; fewer than"
        " labeling.horizon loses none (a resume scores again from its last final label);"
        " 0: at the end only",
    )
    recovery_auroc: float = Field(
        0.9, gt=0, le=1, description="running AUROC that counts as recovered after a change"
    )
    recovery_margin: float = Field(
        0.01,
        ge=0,
        description="recovery_to_tail_frames: the running AUROC counts as back at its"
        " segment's tail level within this margin",
    )
    recovery_window: int = Field(
        20,
        gt=1,
        description="frames of the short running within-row AUROC behind"
        " recovery_within_row_frames (the eval_window of 50 cannot show a recovery sooner"
        " than 50 frames after a change)",
    )
    seed: int = Field(0, description="seed of initialisation and augmentation")

    def paced(self, realtime: bool) -> OnlineConfig:
        """A copy with every ``auto`` pacing setting decided: paced to the sensor clock
        (``--realtime``, a vehicle) the foreground must never wait, while a stream that runs
        as fast as it can is better off giving the trainer the time."""
        choice = REALTIME_PACING if realtime else AS_FAST_PACING
        return self.model_copy(
            update={key: value for key, value in choice.items() if getattr(self, key) == "auto"}
        )


REALTIME_PACING = {
    "background_bookkeeping": True, "read_ahead": 4, "trainer_nice": 19, "background_nice": 10
}
AS_FAST_PACING = {
    "background_bookkeeping": False, "read_ahead": 0, "trainer_nice": 0, "background_nice": 0
}


class Ros2Config(Section):
    """The live ROS 2 node (``online-trav ros2``): rmw_zenoh's wire format over Zenoh. The
    camera matrix, extrinsic and pairing tolerance come from ``sources.rosbag``."""

    distro: Literal["humble", "jazzy", "kilted", "rolling"] = Field(
        "jazzy",
        description="ROS 2 distribution of the system: its message definitions and type"
        " hashes (Jazzy, Kilted and Rolling share them; Humble has none)",
    )
    domain_id: int | None = Field(
        None, ge=0, description="ROS domain id (None: $ROS_DOMAIN_ID, else 0)"
    )
    connect: list[str] = Field(
        ["tcp/localhost:7447"], description="Zenoh endpoints to connect to: the rmw_zenoh router"
    )
    listen: list[str] = Field(
        ["tcp/localhost:0"], description="Zenoh endpoints to listen on, for peers on this host"
    )
    node_name: str = Field("online_trav", description="the node's name in the ROS graph")
    namespace: str = Field("/", description="the node's namespace")
    score_topic: str = Field("~/score", description="score image (32FC1, 0 to 1)")
    mask_topic: str = Field(
        "~/mask", description="thresholded score (mono8, 255 at or above viz.score_threshold)"
    )
    status_topic: str = Field("~/status", description="per-frame status, JSON in std_msgs/String")
    tf_static_topic: str = Field("/tf_static", description="static transforms (the extrinsic)")
    image_transport: Literal["auto", "raw", "compressed"] = Field(
        "auto",
        description="type the image subscription announces (auto: compressed when the topic"
        " ends in /compressed); either type is decoded",
    )
    sensor_qos: Literal["sensor_data", "reliable"] = Field(
        "sensor_data",
        description="QoS of the inputs and outputs: sensor_data (best effort, depth 5, as"
        " camera and LiDAR drivers publish) or reliable (depth 10)",
    )
    pair_wait_s: float = Field(
        0.3, gt=0, description="longest an image waits for its scan before it goes without"
    )
    inbox: int = Field(
        64, gt=0, description="received messages held for the node; beyond, the oldest drop"
    )


class Config(Section):
    sources: SourcesConfig = SourcesConfig()
    odometry: OdometryConfig = OdometryConfig()
    vehicle: VehicleConfig = VehicleConfig()
    viz: VizConfig = VizConfig()
    model: ModelConfig = ModelConfig()
    augment: AugmentConfig = AugmentConfig()
    train: TrainConfig = TrainConfig()
    corridor: CorridorConfig = CorridorConfig()
    evaluation: EvalConfig = EvalConfig()
    labeling: LabelingConfig = LabelingConfig()
    synthetic: SyntheticConfig = SyntheticConfig()
    replay: ReplayConfig = ReplayConfig()
    online: OnlineConfig = OnlineConfig()
    ros2: Ros2Config = Ros2Config()


def for_labeler(config: Config, labeler: str) -> Config:
    """``config`` fitted to where the labels come from (a warning says when it changed).

    The within-row ranking needs labels that follow the surface: corridor labels
    (image-only sources) are a fixed place in the picture, and ranking that place above the
    rest of its row teaches the sides of the road, not the road (CamVid: AUROC 0.975 to
    0.701). For them its weight is set to 0."""
    model = config.model
    if labeler != "corridor" or not model.row_rank_weight:
        return config
    log.warning(
        "corridor labels (no LiDAR) mark a fixed place in the picture: the within-row"
        " ranking (model.row_rank_weight) is off for them"
    )
    fitted = model.model_copy(update={"row_rank_weight": 0.0})
    return config.model_copy(update={"model": fitted})


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key."""


def _format_validation(err: ValidationError, origin: str) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"])
        msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        lines.append(f"{key}: {msg}")
    return f"invalid configuration ({origin}): " + "; ".join(lines)


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply one ``dotted.key=value`` to a nested dict; the value is parsed as YAML."""
    if "=" not in assignment:
        raise ConfigError(f"override {assignment!r} is not of the form dotted.key=value")
    key, raw = assignment.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError(f"override {assignment!r} has an empty key")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"override {key}: {part} is not a section")
        node = child
    node[parts[-1]] = yaml.safe_load(raw) if raw.strip() else None


def load_config(path: str | Path | None = None, overrides: list[str] | tuple = ()) -> Config:
    """Load a preset (or the built-in defaults), apply overrides, validate."""
    data: dict[str, Any] = {}
    origin = "built-in defaults"
    if path is not None:
        path = Path(path)
        origin = str(path)
        if not path.is_file():
            raise ConfigError(f"config file {path} does not exist")
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except (yaml.YAMLError, UnicodeDecodeError) as exc:  # the latter: a binary file
            raise ConfigError(f"config file {path} is not valid YAML: {exc}") from None
        if not isinstance(loaded, dict):
            raise ConfigError(f"config file {path} must hold a mapping at the top level")
        data = loaded
    for assignment in overrides:
        apply_override(data, assignment)
    if overrides:
        origin += " with --set " + ", ".join(overrides)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation(exc, origin)) from None
