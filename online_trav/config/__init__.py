"""Validated configuration: YAML presets plus ``--set dotted.key=value`` overrides.

Every tunable number lives in this package (DESIGN.md), with the paper's value where it
gives one. The defaults of its models are the CPU preset; ``configs/default.yaml`` spells
them out and a test keeps the two equal. Code imports from ``online_trav.config``; the
modules below it split the sections by concern.
"""

from online_trav.config.loading import (
    AugmentConfig,
    Config,
    ConfigError,
    CorridorConfig,
    DenoiseConfig,
    FolderConfig,
    LabelingConfig,
    ModelConfig,
    OcclusionConfig,
    OdometryConfig,
    RellisConfig,
    RosbagConfig,
    SegmentsConfig,
    SynthCameraConfig,
    SyntheticConfig,
    SynthObstacleConfig,
    SynthPresetConfig,
    SynthTrailConfig,
    VehicleConfig,
    VizConfig,
    for_labeler,
    load_config,
)

__all__ = [
    "AugmentConfig",
    "Config",
    "ConfigError",
    "CorridorConfig",
    "DenoiseConfig",
    "FolderConfig",
    "LabelingConfig",
    "ModelConfig",
    "OcclusionConfig",
    "OdometryConfig",
    "RellisConfig",
    "RosbagConfig",
    "SegmentsConfig",
    "SynthCameraConfig",
    "SynthObstacleConfig",
    "SynthPresetConfig",
    "SynthTrailConfig",
    "SyntheticConfig",
    "VehicleConfig",
    "VizConfig",
    "for_labeler",
    "load_config",
]
