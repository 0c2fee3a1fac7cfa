"""Validated configuration: YAML presets plus ``--set dotted.key=value`` overrides.

Every tunable number lives in this package (docs/design.md), with the paper's value where it
gives one. The defaults of its models are the CPU preset; ``configs/default.yaml`` spells
them out and a test keeps the two equal. Code imports from ``online_trav.config``; the
modules below it split the sections by concern.
"""

from online_trav.config.labeling import (
    CorridorConfig,
    DenoiseConfig,
    LabelingConfig,
    OcclusionConfig,
    SegmentsConfig,
)
from online_trav.config.loading import Config, ConfigError, for_labeler, load_config
from online_trav.config.model import AugmentConfig, ModelConfig
from online_trav.config.reporting import VizConfig
from online_trav.config.sources import FolderConfig, RellisConfig, RosbagConfig
from online_trav.config.synthetic import (
    SynthCameraConfig,
    SyntheticConfig,
    SynthObstacleConfig,
    SynthTrailConfig,
)
from online_trav.config.synthetic_appearance import SynthPresetConfig
from online_trav.config.vehicle import OdometryConfig, VehicleConfig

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
