"""Model files of :class:`risk.learned.LearnedRisk`: what a file may hold, and its checks.

A file is read with ``torch.load(weights_only=True)`` (it cannot run code) and every field
is checked before a module is built: types, finite tensors, names and shapes, and (format 4)
a SHA-256 over the tensors and the identity fields. Formats 2 and 3 get every check but the
checksum. Every error is a ValueError that names the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .features import EXTRA_FEATURES, FEATURE_NAMES

# 2: batched heads (w1..b3 of shape (K, ., .)); 3: + optional interaction head;
# 4: + sha256 checksum (see _checksum), config stored as plain JSON-like data
MODEL_FORMAT = 4
READ_FORMATS = (2, 3, 4)
# Fields of a model file: required in every format, optional before format 4, and all of them
# (nothing else) in format 4.
_REQUIRED_FIELDS = frozenset({"format", "feature_names", "hidden", "state_dict"})
_FORMAT4_FIELDS = _REQUIRED_FIELDS | {"interaction", "config", "checksum"}
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _plain(value: Any) -> Any:
    """``value`` as plain data that ``torch.load(weights_only=True)`` reads and JSON can hold:
    None, bool, int, float, str, lists and dicts with str keys. Subclasses of the scalar types
    (numpy's float64, an IntEnum) are converted too: they pickle as their own class, which a
    weights-only load refuses."""
    if value is None:
        return None
    for tp in (bool, int, float, str):  # bool first: a bool is an int
        if isinstance(value, tp):
            return tp(value)
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, (np.ndarray, torch.Tensor)):
        return _plain(value.tolist())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, Mapping):
        return {k if isinstance(k, str) else str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return str(value)


def _check_plain(value: Any, where: str) -> None:
    """Raise ValueError (with ``where``, the field's path) unless ``value`` is plain data."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where} has a key {k!r} that is not a string")
            _check_plain(v, f"{where}.{k}")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    raise ValueError(f"{where} holds a {type(value).__name__}, not plain data")


def _checksum(blob: Mapping[str, Any]) -> str:
    """sha256 hex digest of a model blob's identity fields and state_dict tensors.

    The fields go in as canonical JSON (sorted keys); each tensor, in sorted name order, as
    its name, dtype and shape, then the raw bytes of the contiguous CPU tensor (whose length
    the dtype and shape fix, so the stream is unambiguous).
    """
    h = hashlib.sha256()
    ident = {k: blob[k] for k in ("format", "feature_names", "hidden", "interaction", "config")}
    h.update(json.dumps(ident, sort_keys=True).encode())
    state = blob["state_dict"]
    for name in sorted(state):
        t = state[name].detach().to("cpu")
        # A fresh dense copy: .contiguous() keeps the odd stride of a size-1 dimension (which
        # a damaged file can hold), and a byte view needs stride 1.
        dense = torch.empty(t.shape, dtype=t.dtype).copy_(t).reshape(-1)
        h.update(b"\0" + json.dumps([name, str(t.dtype), list(t.shape)]).encode() + b"\0")
        h.update(dense.view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def _check_tensors(state: Mapping[str, torch.Tensor], prefix: str) -> None:
    """Floating-point, dense, finite tensors and a positive ``std``: a NaN or a zero std
    would otherwise surface only inside a planner, far from the file that caused it."""
    for name, t in state.items():
        if not isinstance(t, torch.Tensor) or t.layout != torch.strided or not t.is_floating_point():
            what = type(t).__name__ if not isinstance(t, torch.Tensor) else f"{t.layout} {t.dtype} tensor"
            raise ValueError(
                f"{prefix}: state_dict[{name!r}] is a {what}, not a dense floating-point tensor"
            )
        if not bool(torch.isfinite(t).all()):
            raise ValueError(f"{prefix}: tensor {name!r} holds NaN or inf")
    std = state.get("std")
    if std is not None and not bool((std > 0).all()):
        raise ValueError(f"{prefix}: tensor 'std' (feature normalisation) must be > 0")


def _check_blob(blob: Any, path: Path) -> dict[str, Any]:
    """Validate the fields of a loaded model file; returns them with the old formats'
    defaults filled in (no interaction head, empty config)."""
    bad = f"model file {path}"
    if not isinstance(blob, dict):
        raise ValueError(f"{bad} is not a LearnedRisk file: it holds a {type(blob).__name__}, not a dict")
    fmt = blob.get("format")
    if type(fmt) is not int or fmt not in READ_FORMATS:
        raise ValueError(f"{bad} has format {fmt!r}, this code reads {READ_FORMATS}")
    required = _FORMAT4_FIELDS if fmt >= 4 else _REQUIRED_FIELDS
    missing = sorted(required - blob.keys())
    if missing:
        raise ValueError(f"{bad} (format {fmt}) lacks the fields {missing}")
    if fmt >= 4:
        extra = sorted(map(str, blob.keys() - _FORMAT4_FIELDS))
        if extra:
            raise ValueError(f"{bad} (format {fmt}) has unknown fields {extra}")
        if not isinstance(blob["checksum"], str):
            raise ValueError(f"{bad}: checksum must be a str, got {type(blob['checksum']).__name__}")
    names = blob["feature_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{bad}: feature_names must be a non-empty list of str, got {names!r}")
    hidden = blob["hidden"]
    if type(hidden) is not int or hidden < 1:  # type(): a bool is an int, and not a width
        raise ValueError(f"{bad}: hidden must be a positive int, got {hidden!r}")
    interaction = blob.get("interaction", False)
    if type(interaction) is not bool:
        raise ValueError(f"{bad}: interaction must be a bool, got {interaction!r}")
    unknown = [n for n in names if n not in FEATURE_NAMES and n not in EXTRA_FEATURES]
    if unknown:
        raise ValueError(f"{bad} has heads for unknown features {unknown}")
    if len(set(names)) != len(names):
        raise ValueError(f"{bad}: feature_names repeat a feature: {names}")
    six = len(FEATURE_NAMES)
    if interaction and (tuple(names[:six]) != FEATURE_NAMES or any(n not in EXTRA_FEATURES for n in names[six:])):
        raise ValueError(
            f"{bad}: an interaction head needs the features {FEATURE_NAMES} in order first, got {names}"
        )
    config = blob.get("config", {})
    if config is None and fmt < 4:  # an old model saved without a config
        config = {}
    if not isinstance(config, dict):
        raise ValueError(f"{bad}: config must be a dict, got {type(config).__name__}")
    try:
        _check_plain(config, f"{bad}: config")
    except RecursionError:  # unpickling nests iteratively, the check recurses
        raise ValueError(f"{bad}: config is nested too deeply") from None
    state = blob["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) for k in state):
        raise ValueError(f"{bad}: state_dict must be a dict of named tensors, got {type(state).__name__}")
    _check_tensors(state, bad)
    return {"format": fmt, "feature_names": names, "hidden": hidden, "interaction": interaction,
            "config": config}


def _check_shapes(state: Mapping[str, torch.Tensor], want: Mapping[str, torch.Tensor], path: Path) -> None:
    missing, extra = sorted(want.keys() - state.keys()), sorted(state.keys() - want.keys())
    if missing or extra:
        raise ValueError(f"model file {path} does not fit this LearnedRisk: missing tensors {missing}, "
                         f"unexpected tensors {extra}")
    for name, w in want.items():
        if tuple(state[name].shape) != tuple(w.shape):
            raise ValueError(f"model file {path} does not fit this LearnedRisk: tensor {name!r} has shape "
                             f"{tuple(state[name].shape)}, the model needs {tuple(w.shape)}")


def _load_error(e: Exception) -> str:
    """A short reason from a torch.load failure. A weights-only refusal's message starts with
    advice to retry with the safe loader switched off, which is exactly what must not be done: keep
    only its paragraph naming what was refused."""
    parts = [p.strip() for p in _ANSI.sub("", str(e)).split("\n\n") if p.strip()]
    if len(parts) > 1 and parts[0].startswith("Weights only load failed"):
        parts = parts[1:]
    return f"{type(e).__name__}: {parts[0] if parts else 'no detail'}"
