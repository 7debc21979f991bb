"""Configuration: YAML -> validated, frozen dataclasses (see docs/configuration.md)."""

from soapy_pwfs.config.loader import (
    config_from_dict,
    config_to_dict,
    dump_config,
    load_config,
)
from soapy_pwfs.config.schema import SimulationConfig

__all__ = ["SimulationConfig", "config_from_dict", "config_to_dict", "dump_config", "load_config"]
