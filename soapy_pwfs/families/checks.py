"""Checks shared by family members' ``from_config``."""

from __future__ import annotations

import math

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError


def require_finite(key: str, value: float, fix: str) -> None:
    """ConfigError on ``key`` unless ``value`` is a finite number."""
    if not math.isfinite(value):
        raise ConfigError(key, f"must be finite (got {value!r}); {fix}")


def frame_time_s(config: SimulationConfig) -> float:
    """One WFS frame [s], checked."""
    require_finite("loop.frame_rate_hz", config.loop.frame_rate_hz, "give the rate in Hz")
    return 1.0 / config.loop.frame_rate_hz
