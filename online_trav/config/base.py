"""What every config section shares: unknown keys and non-finite numbers are errors."""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict


def _ordered_range(value: tuple[float, float]) -> tuple[float, float]:
    if not 0 < value[0] <= value[1]:
        raise ValueError(f"needs 0 < low <= high, got {value}")
    return value


PositiveRange = Annotated[tuple[float, float], AfterValidator(_ordered_range)]


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, never silently ignored."""

    # a non-finite number is never a setting: online.lr=1e999 trained to NaN weights
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)
