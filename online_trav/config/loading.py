"""The whole configuration and how it is made: a YAML preset or the built-in defaults,
``--set dotted.key=value`` overrides, validation errors that name the key."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from online_trav.config.base import Section
from online_trav.config.labeling import CorridorConfig, LabelingConfig
from online_trav.config.mapping import MappingConfig
from online_trav.config.model import AugmentConfig, ModelConfig, TrainConfig
from online_trav.config.online import OnlineConfig, ReplayConfig
from online_trav.config.reporting import EvalConfig, VizConfig
from online_trav.config.ros2 import Ros2Config
from online_trav.config.sources import SourcesConfig
from online_trav.config.synthetic import SyntheticConfig
from online_trav.config.vehicle import OdometryConfig, VehicleConfig

log = logging.getLogger(__name__)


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
    mapping: MappingConfig = MappingConfig()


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


def format_validation(err: ValidationError, origin: str) -> str:
    """One line naming ``origin`` (a file, the defaults and their ``--set``) and each bad
    key: what ``--set`` errors say, and what a run's model.json or a checkpoint's settings
    say when read back."""
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"])
        msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        lines.append(f"{key}: {msg.removeprefix('Value error, ')}")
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
    try:
        node[parts[-1]] = yaml.safe_load(raw) if raw.strip() else None
    except (yaml.YAMLError, RecursionError) as exc:  # '[' ended in a yaml ParserError
        problem = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"override {key}: {raw!r} is not a YAML value ({problem})") from None


def load_config(path: str | Path | None = None, overrides: list[str] | tuple = ()) -> Config:
    """Load a preset (or the built-in defaults), apply overrides, validate."""
    data: dict[str, Any] = {}
    origin = "built-in defaults"
    if path is not None:
        path = Path(path)
        origin = str(path)
        if path.is_dir():
            raise ConfigError(f"config file {path} is a folder: give a YAML file in it")
        if not path.is_file():
            raise ConfigError(f"config file {path} does not exist")
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as exc:  # binary, deep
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
        raise ConfigError(format_validation(exc, origin)) from None
