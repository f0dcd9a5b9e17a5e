"""Typed, validated configuration (YAML + dataclasses): the one source of constants."""
from .schema import ConfigError, load_section, quantity, read_yaml, to_dict
from .platform import (PlatformConfig, LoadConfig, load_platform_config, merge,
                       DEFAULT_PLATFORM_YAML)

__all__ = ["ConfigError", "load_section", "quantity", "read_yaml", "to_dict", "PlatformConfig",
           "LoadConfig", "load_platform_config", "merge", "DEFAULT_PLATFORM_YAML"]
