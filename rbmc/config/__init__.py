"""Experiment configs: a pydantic schema for TOML files, overrides and sweep expansion."""

from rbmc.config.loader import ConfigError as ConfigError, expand_sweep as expand_sweep, load_config as load_config
from rbmc.config.schema import Config as Config
