"""Loading, overriding and expanding experiment configs (TOML files, never executed)."""

from __future__ import annotations

import copy
import itertools
import json
import os
import tomllib
from typing import Any

from pydantic import ValidationError

from rbmc.config.schema import Config


class ConfigError(ValueError):
    """A bad config: the message names the key and the allowed values."""


def _format_validation_error(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not isinstance(p, int) or True)
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        got = e.get("input")
        shown = "" if e["type"] in ("extra_forbidden", "missing") or isinstance(got, dict) else f" (got {got!r})"
        lines.append(f"{loc}: {msg}{shown}")
    return f"{source}: " + "; ".join(lines)


def validate(data: dict, source: str = "config") -> Config:
    """Validate a config dict; raise ConfigError naming every bad key."""
    try:
        cfg = Config.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_validation_error(e, source)) from None
    for key, values in cfg.sweep.items():
        for v in values:
            try:
                apply_overrides(cfg.model_dump(), {key: v}, source=f"{source}: sweep.{key}")
            except ConfigError as e:
                raise ConfigError(str(e)) from None
    return cfg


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


def get_key(data: dict, dotted: str):
    node = data
    for p in dotted.split("."):
        node = node[p]
    return node


def apply_overrides(data: dict, overrides: dict[str, Any], source: str = "--set") -> Config:
    """Return the validated config of ``data`` (a full dict, e.g. Config.model_dump()) with dotted
    keys replaced."""
    data = copy.deepcopy(data)
    for k, v in overrides.items():
        if k == "sweep" or k.startswith("sweep."):
            raise ConfigError(f"{source}: cannot sweep or override the sweep table itself ({k!r})")
        set_key(data, k, v, source)
    data["sweep"] = {}
    try:
        return Config.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_validation_error(e, source)) from None


def load_config(path: str | os.PathLike | None = None, overrides: list[str] | None = None) -> Config:
    """Read a TOML config (or the built-in default when ``path`` is None), apply ``key=value``
    overrides, validate. Every failure is a ConfigError with one readable line."""
    if path is None:
        data: dict = {}
        source = "default config"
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
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        full = validate(data, source).model_dump()
        sweep = dict(data.get("sweep", {}))
        if key.startswith("sweep."):
            val = parse_value(text)
            sweep[key[len("sweep."):]] = val if isinstance(val, list) else [val]
            data = {**data, "sweep": sweep}
            continue
        set_key(full, key, parse_value(text), f"--set {key}")
        full["sweep"] = sweep
        data = full
    cfg = validate(data, source)
    return cfg


def expand_sweep(cfg: Config) -> list[tuple[dict[str, Any], Config]]:
    """The cartesian product of the sweep axes: a list of (axis values, resolved cell config)."""
    if not cfg.sweep:
        return [({}, cfg.model_copy(update={"sweep": {}}))]
    keys = list(cfg.sweep)
    base = cfg.model_dump()
    cells = []
    for values in itertools.product(*(cfg.sweep[k] for k in keys)):
        point = dict(zip(keys, values))
        cells.append((point, apply_overrides(base, point, source=f"sweep cell {json.dumps(point)}")))
    return cells
