"""Validated configuration: YAML presets plus ``--set dotted.key=value`` overrides.

Every tunable number lives in this package (docs/design.md), with the paper's value where it
gives one. The defaults of its models are the CPU preset; ``configs/default.yaml`` spells
them out and a test keeps the two equal. Code imports from ``online_trav.config``; the
modules below it split the sections by concern.
"""

from online_trav.config.labeling import (
    CorridorConfig,
    DenoiseConfig,
    GroundConfig,
    LabelingConfig,
    OcclusionConfig,
    SegmentsConfig,
)
from online_trav.config.loading import Config, ConfigError, for_labeler, load_config
from online_trav.config.mapping import MappingConfig
from online_trav.config.model import AugmentConfig, ModelConfig, TrainConfig
from online_trav.config.online import OnlineConfig, ReplayConfig
from online_trav.config.reporting import EvalConfig, VizConfig
from online_trav.config.ros2 import Ros2Config
from online_trav.config.sources import (
    FolderConfig,
    KittiConfig,
    RellisConfig,
    RosbagConfig,
    SourcesConfig,
)
from online_trav.config.synthetic import (
    SynthCameraConfig,
    SyntheticConfig,
    SynthGroundConfig,
    SynthHazardConfig,
    SynthHeadlightConfig,
    SynthLidarConfig,
    SynthObstacleConfig,
    SynthTerrainConfig,
    SynthTrailConfig,
)
from online_trav.config.synthetic_appearance import SynthMaterialConfig, SynthPresetConfig
from online_trav.config.vehicle import OdometryConfig, VehicleConfig

__all__ = [
    "AugmentConfig",
    "Config",
    "ConfigError",
    "CorridorConfig",
    "DenoiseConfig",
    "EvalConfig",
    "FolderConfig",
    "KittiConfig",
    "LabelingConfig",
    "MappingConfig",
    "ModelConfig",
    "OcclusionConfig",
    "OdometryConfig",
    "OnlineConfig",
    "RellisConfig",
    "ReplayConfig",
    "Ros2Config",
    "RosbagConfig",
    "GroundConfig",
    "SegmentsConfig",
    "SourcesConfig",
    "SynthCameraConfig",
    "SynthGroundConfig",
    "SynthHeadlightConfig",
    "SynthLidarConfig",
    "SynthMaterialConfig",
    "SynthHazardConfig",
    "SynthObstacleConfig",
    "SynthPresetConfig",
    "SynthTerrainConfig",
    "SynthTrailConfig",
    "SyntheticConfig",
    "TrainConfig",
    "VehicleConfig",
    "VizConfig",
    "for_labeler",
    "load_config",
]
