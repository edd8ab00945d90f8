"""Loading, overriding and expanding experiment configs (TOML files, never executed)."""

from __future__ import annotations

import copy
import itertools
import json
import os
import tomllib
from typing import Any

from pydantic import ValidationError

from rbmc.config.schema import FULL_DUMP, Config
from rbmc.errors import InputError

_FULL = {FULL_DUMP: True}  # every key, defaults included (Planning leaves some out otherwise)


class ConfigError(InputError):
    """A bad config: the message names the key and the allowed values."""


#: Keys that cannot be sweep axes: they name or place the run, or only change how it executes
#: (chunking, progress, sharding, caching), never its numbers, so every cell would be identical.
NOT_SWEEPABLE = ("name", "output", "evaluation.chunk_size", "evaluation.progress",
                 "evaluation.shard", "evaluation.host_threads", "physics.chunk_size", "planning.cache")


#: One wording for the strict type errors of the schema (booleans and strings are not numbers).
_TYPE_MESSAGES = {"float_type": "expected a number", "int_type": "expected a number (an integer)",
                  "bool_type": "expected true or false", "string_type": "expected a string",
                  "model_type": "expected a table", "model_attributes_type": "expected a table",
                  "dict_type": "expected a table"}


def _format_validation_error(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not isinstance(p, int) and not str(p).startswith("function-"))
        entry = [str(p) for p in e["loc"] if isinstance(p, int)]
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        msg = _TYPE_MESSAGES.get(e["type"], msg)
        if e["type"] == "value_error":  # rbmc._validate's rules (ranges, flags) and the schema's own checks
            msg = msg.removeprefix("Value error, ")
        got = e.get("input")
        shown = "" if e["type"] in ("extra_forbidden", "missing") or isinstance(got, dict) or \
            (e["type"] == "value_error" and (" got " in msg or "outside the allowed range" in msg)) else f"got {got!r}"
        shown = ", ".join(([f"entry {'.'.join(entry)}"] if entry else []) + ([shown] if shown else []))
        shown = f" ({shown})" if shown else ""
        lines.append(f"{loc}: {msg}{shown}")
    return f"{source}: " + "; ".join(lines)


def _model(data: dict, source: str) -> Config:
    """The schema check of one config dict (types, ranges, unknown keys, files)."""
    try:
        cfg = Config.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_validation_error(e, source)) from None
    _check_files(cfg, source)
    return cfg


def validate(data: dict, source: str = "config") -> Config:
    """Validate a config dict; raise ConfigError naming every bad key."""
    cfg = _model(data, source)
    for key in cfg.sweep:
        if key == "sweep" or key.startswith("sweep.") or key in NOT_SWEEPABLE:
            raise ConfigError(f"{source}: sweep.{key}: cannot be a sweep axis (it does not change the results; "
                              f"not sweepable: {list(NOT_SWEEPABLE)} and the sweep table itself)")
    for key, values in cfg.sweep.items():
        for v in values:
            try:
                apply_overrides(cfg.model_dump(context=_FULL), {key: v}, source=f"{source}: sweep.{key}")
            except ConfigError as e:
                raise ConfigError(str(e)) from None
    _check_combinations(cfg, source)
    return cfg


def _check_combinations(cfg: Config, source: str) -> None:
    """Cross-field rules the per-key schema cannot express (checked before anything runs)."""
    if cfg.physics.enabled:
        from rbmc.models import PhysicsOptions  # validates e.g. physics_hz / control_hz, settle_time

        try:
            PhysicsOptions.from_table(cfg.physics)
        except ValueError as e:
            raise ConfigError(f"{source}: {e}") from None


def parse_value(text: str) -> Any:
    """Parse a --set value as a TOML value (numbers, booleans, strings, lists); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def set_key(data: dict, dotted: str, value: Any, source: str) -> None:
    parts = dotted.split(".")
    node = data
    for i, p in enumerate(parts[:-1]):
        if not isinstance(node, dict) or p not in node or not isinstance(node[p], dict):
            raise ConfigError(f"{source}: unknown key {'.'.join(parts[: i + 1])!r}")
        node = node[p]
    if not isinstance(node, dict) or parts[-1] not in node:
        raise ConfigError(f"{source}: unknown key {dotted!r}")
    node[parts[-1]] = value


def apply_overrides(data: dict, overrides: dict[str, Any], source: str = "--set") -> Config:
    """Return the validated config of ``data`` (a full dict, e.g. Config.model_dump()) with dotted
    keys replaced."""
    data = copy.deepcopy(data)
    for k, v in overrides.items():
        if k == "sweep" or k.startswith("sweep."):
            raise ConfigError(f"{source}: cannot sweep or override the sweep table itself ({k!r})")
        set_key(data, k, v, source)
    data["sweep"] = {}
    cfg = _model(data, source)
    return cfg


def _check_files(cfg: Config, source: str) -> None:
    """A config's paths: the output is not empty; files it names load now, not hours later
    inside a sweep cell."""
    if not cfg.output.strip():
        raise ConfigError(f"{source}: output: must be a non-empty path")
    if cfg.caves.sites_file is not None:
        from rbmc.models import Cave

        try:
            Cave.load(cfg.caves.sites_file, radius=cfg.caves.radius, length=cfg.caves.length)
        except (OSError, ValueError) as e:
            raise ConfigError(f"{source}: caves.sites_file: {e}") from None


DEFAULT_CONFIG = "default.toml"  # shipped in this package (rbmc/config/default.toml); configs/default.toml is it


def default_config_text() -> str:
    """The text of the shipped default config (the paper's Fig. 7 study), read from the package."""
    from importlib.resources import files

    return files("rbmc.config").joinpath(DEFAULT_CONFIG).read_text(encoding="utf-8")


def load_config(path: str | os.PathLike | None = None, overrides: list[str] | None = None) -> Config:
    """Read a TOML config (or the shipped default config, rbmc/config/default.toml, when ``path``
    is None), apply ``key=value`` overrides, validate. Every failure is a ConfigError with one
    readable line."""
    if path is None:
        source = "default config"
        try:
            data: dict = tomllib.loads(default_config_text())
        except (OSError, tomllib.TOMLDecodeError) as e:  # a broken installation, not a user error
            raise ConfigError(f"default config (rbmc/config/{DEFAULT_CONFIG}): cannot be read ({e}); "
                              "reinstall rbmc") from None
    else:
        p = os.fspath(path)
        source = p
        try:
            with open(p, "rb") as f:
                data = tomllib.load(f)
        except FileNotFoundError:
            raise ConfigError(f"config file {p!r}: no such file") from None
        except IsADirectoryError:
            raise ConfigError(f"config file {p!r}: is a directory") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config file {p!r}: not valid TOML ({e})") from None
        except UnicodeDecodeError:
            raise ConfigError(f"config file {p!r}: not a text file") from None
    if not overrides:
        return validate(data, source)
    try:  # the file's own values, structurally valid, as a full dict to override
        full = Config.model_validate({**data, "sweep": {}}).model_dump(context=_FULL)
    except ValidationError as e:
        raise ConfigError(_format_validation_error(e, source)) from None
    sweep = dict(data.get("sweep", {})) if isinstance(data.get("sweep", {}), dict) else data.get("sweep")
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        val = parse_value(text)
        if key == "sweep":
            raise ConfigError(f"--set {item!r}: the sweep table is not a value; give axes as --set sweep.KEY=[v1, v2]")
        if key.startswith("sweep."):
            sweep[key[len("sweep."):]] = val if isinstance(val, list) else [val]
        else:
            set_key(full, key, val, f"--set {key}")
    full["sweep"] = sweep
    return validate(full, f"{source} with --set overrides")


def expand_sweep(cfg: Config) -> list[tuple[dict[str, Any], Config]]:
    """The cartesian product of the sweep axes: a list of (axis values, resolved cell config)."""
    if not cfg.sweep:
        return [({}, cfg.model_copy(update={"sweep": {}}))]
    keys = list(cfg.sweep)
    base = cfg.model_dump(context=_FULL)
    cells = []
    for values in itertools.product(*(cfg.sweep[k] for k in keys)):
        point = dict(zip(keys, values))
        cells.append((point, apply_overrides(base, point, source=f"sweep cell {json.dumps(point)}")))
    return cells
