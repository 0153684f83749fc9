"""Typed run configs: a dataclass holds the defaults, YAML files only override them.

``load(cls, path, overrides)`` builds a (nested) dataclass from the defaults, the YAML file
and ``key=value`` overrides, checking every key and type (with the simulator config's
:func:`envs.config.coerce`, so both kinds of config accept and reject the same values);
errors name the dotted key. :class:`ConfigError` is the simulator's, re-exported.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import typing
from pathlib import Path
from typing import Any

import yaml

from envs.config import ConfigError, coerce, read_yaml, yaml_problem
from risk.yamlio import load as yaml_load
from risk.yamlio import short_repr

__all__ = ["ConfigError", "load", "load_section", "to_dict", "config_hash", "parse_overrides", "read_yaml",
           "short_repr", "check_seed", "check_at_most", "SEED_MAX", "SECTIONS"]

SECTIONS = ("fit", "rl", "evaluate")
"""Sections of a shared config file (e.g. configs/quick.yaml), one per script."""
SEED_MAX = 2**32 - 1
"""Largest seed of a job: numpy's ``default_rng`` and ``SeedSequence``, ``torch.manual_seed``
and SB3's ``set_random_seed`` all take 0 .. 2**32 - 1 (the trial seeds are 32-bit too)."""


def check_seed(seed: int, key: str = "seed") -> None:
    """Raise ConfigError, naming ``key`` and the range, unless ``0 <= seed <= SEED_MAX``."""
    if not 0 <= seed <= SEED_MAX:
        raise ConfigError(f"{key} must be in [0, 2**32 - 1] = [0, {SEED_MAX}], got {short_repr(seed)}")


def check_at_most(value: float, hi: float, key: str) -> None:
    """Raise ConfigError, naming ``key`` and the bound, when ``value > hi``."""
    if value > hi:
        raise ConfigError(f"{key} must be at most {hi:,}, got {short_repr(value)}")


def to_dict(cfg: Any) -> dict:
    """Plain dict of a (nested) dataclass (or a dict), for YAML/JSON."""
    data = dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else cfg
    return json.loads(json.dumps(data, default=str))


def config_hash(cfg: Any) -> str:
    """Short stable hash of a config's content."""
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()[:12]


def _build(tp: type, value: Any, key: str) -> Any:
    """A nested dataclass of a run config: its defaults merged with ``value``."""
    if not isinstance(value, dict):
        raise ConfigError(f"{key}: expected a mapping, got {short_repr(value)}")
    return _merge(tp(), value, key + ".")


def _merge(base: Any, data: dict, prefix: str = "") -> Any:
    hints = typing.get_type_hints(type(base))
    names = {f.name for f in dataclasses.fields(base)}
    changes = {}
    for k, v in data.items():
        if k not in names:
            raise ConfigError(f"unknown config key {prefix}{short_repr(k)}; known: {sorted(names)}")
        tp = hints[k]
        if dataclasses.is_dataclass(tp) and isinstance(v, dict):
            changes[k] = _merge(getattr(base, k), v, f"{prefix}{k}.")
        else:
            changes[k] = coerce(tp, v, prefix + k, _build)
    out = dataclasses.replace(base, **changes)
    check = getattr(out, "validate", None)
    if check is not None:
        check()
    return out


def parse_overrides(items: list[str] | None) -> dict:
    """``["a.b=3", "c=x"]`` -> nested dict, values parsed as YAML (the config files' strict
    loader, :func:`risk.yamlio.load`: no anchors, aliases or duplicate keys).

    A later override of the same key wins (``a=1 a=2`` sets 2). Overrides that set a key
    both as a whole and inside it (``a=1 a.b=2``, in either order) clash: ConfigError
    naming both.
    """
    out: dict = {}
    given: dict[tuple[str, ...], str] = {}  # dotted key of each override -> the override
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"override {short_repr(item)} must look like key=value")
        key, raw = item.split("=", 1)
        parts = tuple(key.split("."))
        if not all(p.strip() for p in parts):
            raise ConfigError(f"override {short_repr(item)}: empty key in {short_repr(key)}")
        for other, before in given.items():
            n = min(len(other), len(parts))
            if other != parts and other[:n] == parts[:n]:
                whole = ".".join(parts[:n])
                raise ConfigError(f"overrides {short_repr(before)} and {short_repr(item)} clash: "
                                  f"one sets {whole} as a whole, "
                                  "the other a key inside it")
        try:
            value = yaml_load(raw)  # the config files' strict YAML: no aliases, no duplicate keys
        except yaml.YAMLError as e:
            raise ConfigError(f"override {short_repr(item)}: value is not valid YAML ({yaml_problem(e)})") from None
        given[parts] = item
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def _deep_update(a: dict, b: dict) -> dict:
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(a.get(k), dict):
            _deep_update(a[k], v)
        else:
            a[k] = v
    return a


def load(cls: type, path: str | Path | None = None, overrides: dict | None = None):
    """Defaults of ``cls``, overridden by the YAML at ``path``, then by ``overrides``."""
    data: dict = {} if path is None else read_yaml(path)
    if overrides:
        data = _deep_update(data, overrides)
    return _merge(cls(), data)


def load_section(cls: type, path: str | Path, section: str, overrides: dict | None = None):
    """Like :func:`load`, for a file that may hold several scripts' sections.

    A file with any top-level key in :data:`SECTIONS` is sectioned: ``section`` is read
    (missing = defaults). Otherwise the whole file configures ``cls``.
    """
    p = Path(path)
    raw = read_yaml(p)
    if any(k in SECTIONS for k in raw):
        unknown = [k for k in raw if k not in SECTIONS]
        if unknown:
            raise ConfigError(f"{p}: unknown section(s) {short_repr(unknown)}; sections are {SECTIONS}")
        data = raw.get(section) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: section {section!r} must be a mapping, got {short_repr(data)}")
        data = dict(data)
    else:
        data = raw
    return _merge(cls(), _deep_update(data, overrides or {}))
