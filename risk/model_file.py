"""Model files of :class:`risk.learned.LearnedRisk`: what a file may hold, and its checks.

A model file is the zip archive ``torch.save`` writes: ``data.pkl`` (a pickle of one dict of
plain data and tensors) and one uncompressed record ``data/<key>`` per tensor storage.
:func:`read_model_file` reads it in two passes, and nothing the file names is run or
allocated before it has been checked:

1. Without unpickling anything (:func:`risk.torch_archive.scan`): the zip's directory and
   ``data.pkl``, walked opcode by opcode; only plain data, ``OrderedDict`` and plain tensors
   are known, any other global is refused by name, and no record may unpack to more than
   the whole file or differ from the size its storage declares. Then every field is type-
   and range-checked (``hidden`` in 1..:data:`MAX_HIDDEN`), and every tensor must have the
   shape the fields give the module and fill a storage of its own (no view into a bigger
   one), so what ``torch.load`` will allocate is known and bounded by the file's size.
2. ``torch.load(weights_only=True)`` then reads the tensors, which must be finite (and
   ``std > 0``), and for format 4 the checksum is recomputed over their bytes as loaded.

The checksum (format 4: SHA-256 over the identity fields and every tensor's name, dtype,
shape and bytes) detects accidental damage: a truncated or partly overwritten file, a
flipped byte, a field or weight edited without recomputing it. It is not a signature:
anyone can alter a weight and recompute it with :func:`_checksum`, so it says nothing
about who made a file or whether its weights are any good. What keeps a model file from
running code is the weights-only reading of steps 1 and 2, not the checksum.

Formats 2 and 3 have no checksum: they are read only on request (``allow_unchecked=True``,
with a warning), and get every other check. Every error is a ValueError that names the
file, on one line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import re
import reprlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .features import EXTRA_FEATURES, FEATURE_NAMES
from .torch_archive import TensorRef, scan

# 2: batched heads (w1..b3 of shape (K, ., .)); 3: + optional interaction head;
# 4: + sha256 checksum (see _checksum), config stored as plain JSON-like data
MODEL_FORMAT = 4
READ_FORMATS = (2, 3, 4)
UNCHECKED_FORMATS = (2, 3)
"""Formats without a checksum: read only with ``allow_unchecked=True``, with a warning."""
MAX_HIDDEN = 4096
"""Widest hidden layer a model file may declare: with at most 8 heads, 512 MB of float32
weights, so no file can ask for more memory than that before its tensors are read."""
# Fields of a model file: required in every format, optional before format 4, and all of them
# (nothing else) in format 4.
_REQUIRED_FIELDS = frozenset({"format", "feature_names", "hidden", "state_dict"})
_FORMAT4_FIELDS = _REQUIRED_FIELDS | {"interaction", "config", "checksum"}
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_HEX64 = re.compile(r"[0-9a-f]{64}")
_short = reprlib.Repr()
_short.maxstring = _short.maxother = 40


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
    kind = "Tensor" if isinstance(value, TensorRef) else type(value).__name__
    raise ValueError(f"{where} holds a {kind}, not plain data")


# -- checks ------------------------------------------------------------------------------------
def _fills_storage(shape: tuple[int, ...], stride: tuple[int, ...], offset: int, storage_numel: int) -> bool:
    """True if a tensor is its whole storage, in row-major order (the stride of a size-1
    dimension does not matter: torch.save keeps whatever it was)."""
    if offset != 0 or storage_numel != math.prod(shape):
        return False
    step = 1
    for n, st in zip(reversed(shape), reversed(stride)):
        if n != 1 and st != step:
            return False
        step *= n
    return True


def _storage_of(t: torch.Tensor | TensorRef) -> tuple[object, int, int]:
    """(identity, offset, numel) of a tensor's storage."""
    if isinstance(t, TensorRef):
        return t.storage, t.offset, t.storage.numel
    s = t.untyped_storage()
    return (s.data_ptr() or id(t)), t.storage_offset(), s.nbytes() // t.element_size()


def _check_own_storages(state: Mapping[str, Any], prefix: str) -> None:
    """Each tensor fills a storage of its own, so what is read for it is exactly its bytes:
    a view into a bigger storage would load bytes that no check and no checksum sees."""
    owner: dict[object, str] = {}
    for name, t in state.items():
        key, offset, numel = _storage_of(t)
        if not _fills_storage(tuple(t.shape), tuple(t.stride()), offset, numel):
            raise ValueError(f"{prefix}: tensor {name!r} of shape {tuple(t.shape)} is a view into a storage of "
                             f"{numel} elements (offset {offset}, strides {tuple(t.stride())}); a model file "
                             "holds each tensor in a storage of its own")
        if key in owner:
            raise ValueError(f"{prefix}: tensors {owner[key]!r} and {name!r} share one storage")
        owner[key] = name


def _own_storage(t: torch.Tensor) -> torch.Tensor:
    """``t`` if it fills its storage, else a compact copy (what :meth:`LearnedRisk.save` writes)."""
    if _fills_storage(tuple(t.shape), t.stride(), *_storage_of(t)[1:]):
        return t
    return t.clone(memory_format=torch.contiguous_format)


def _checksum(blob: Mapping[str, Any]) -> str:
    """sha256 hex digest of a model blob's identity fields and state_dict tensors.

    The fields go in as canonical JSON (sorted keys); each tensor, in sorted name order, as
    its name, dtype and shape, then every byte of its storage, which it must fill (see
    :func:`_check_own_storages`): the bytes hashed are the bytes loaded, and their length
    the dtype and shape fix, so the stream is unambiguous. For such a tensor these are the
    bytes of the tensor itself, as format 4 always hashed them.
    """
    h = hashlib.sha256()
    ident = {k: blob[k] for k in ("format", "feature_names", "hidden", "interaction", "config")}
    h.update(json.dumps(ident, sort_keys=True).encode())
    state = blob["state_dict"]
    _check_own_storages(state, "checksum")
    for name in sorted(state):
        t = state[name].detach()
        if t.device.type != "cpu":
            t = _own_storage(t.to("cpu"))
        raw = torch.empty(0, dtype=torch.uint8).set_(t.untyped_storage())
        h.update(b"\0" + json.dumps([name, str(t.dtype), list(t.shape)]).encode() + b"\0")
        h.update(raw.numpy())
    return h.hexdigest()


def _check_tensors(state: Mapping[str, Any], prefix: str) -> None:
    """Floating-point, dense, finite tensors and a positive ``std``: a NaN or a zero std
    would otherwise surface only inside a planner, far from the file that caused it. A
    :class:`TensorRef` (not read yet) gets the type checks only."""
    for name, t in state.items():
        if isinstance(t, TensorRef):
            if not t.is_floating_point():
                raise ValueError(f"{prefix}: state_dict[{name!r}] is a {t.layout} {t.dtype} tensor, not a dense "
                                 "floating-point tensor")
            continue
        if not isinstance(t, torch.Tensor) or t.layout != torch.strided or not t.is_floating_point():
            what = type(t).__name__ if not isinstance(t, torch.Tensor) else f"{t.layout} {t.dtype} tensor"
            raise ValueError(
                f"{prefix}: state_dict[{name!r}] is a {what}, not a dense floating-point tensor"
            )
        if not bool(torch.isfinite(t).all()):
            raise ValueError(f"{prefix}: tensor {name!r} holds NaN or inf")
    std = state.get("std")
    if isinstance(std, torch.Tensor) and not bool((std > 0).all()):
        raise ValueError(f"{prefix}: tensor 'std' (feature normalisation) must be > 0")


def _check_blob(blob: Any, path: Path, allow_unchecked: bool = False) -> dict[str, Any]:
    """Validate the fields of a model file (as declared, or as loaded); returns them with the
    old formats' defaults filled in (no interaction head, empty config)."""
    bad = f"model file {path}"
    if not isinstance(blob, dict):
        raise ValueError(f"{bad} is not a LearnedRisk file: it holds a {type(blob).__name__}, not a dict")
    fmt = blob.get("format")
    if fmt == 5:
        raise ValueError(f"{bad} is a decomposed model (format 5, curves and pair elements): read it with "
                         "risk.learned.load_model or risk.decomposed.DecomposedRisk.load")
    if type(fmt) is not int or fmt not in READ_FORMATS:
        raise ValueError(f"{bad} has format {fmt!r}, this code reads {READ_FORMATS}")
    if fmt in UNCHECKED_FORMATS and not allow_unchecked:
        raise ValueError(f"{bad} is format {fmt}, from before model files had a checksum (a changed weight in it "
                         "cannot be detected): if you trust it, load it with LearnedRisk.load(path, "
                         f"allow_unchecked=True) and save it again as format {MODEL_FORMAT}")
    required = _REQUIRED_FIELDS if fmt in UNCHECKED_FORMATS else _FORMAT4_FIELDS
    missing = sorted(required - blob.keys())
    if missing:
        raise ValueError(f"{bad} (format {fmt}) lacks the fields {missing}")
    if fmt not in UNCHECKED_FORMATS:
        extra = sorted(map(str, blob.keys() - _FORMAT4_FIELDS))
        if extra:
            raise ValueError(f"{bad} (format {fmt}) has unknown fields {extra}")
        checksum = blob["checksum"]
        if not isinstance(checksum, str) or not _HEX64.fullmatch(checksum):
            raise ValueError(f"{bad}: checksum must be a str of 64 hex digits (sha256), got {_short.repr(checksum)}")
    names = blob["feature_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{bad}: feature_names must be a non-empty list of str, got {_short.repr(names)}")
    hidden = blob["hidden"]
    if type(hidden) is not int or not 1 <= hidden <= MAX_HIDDEN:  # type(): a bool is an int, and not a width
        raise ValueError(f"{bad}: hidden must be a positive int up to {MAX_HIDDEN}, got {_short.repr(hidden)}")
    interaction = blob.get("interaction", False)
    if type(interaction) is not bool:
        raise ValueError(f"{bad}: interaction must be a bool, got {_short.repr(interaction)}")
    unknown = [n for n in names if n not in FEATURE_NAMES and n not in EXTRA_FEATURES]
    if unknown:
        raise ValueError(f"{bad} has heads for unknown features {_short.repr(unknown)}")
    if len(set(names)) != len(names):
        raise ValueError(f"{bad}: feature_names repeat a feature: {names}")
    six = len(FEATURE_NAMES)
    if interaction and (tuple(names[:six]) != FEATURE_NAMES or any(n not in EXTRA_FEATURES for n in names[six:])):
        raise ValueError(
            f"{bad}: an interaction head needs the features {FEATURE_NAMES} in order first, got {names}"
        )
    config = blob.get("config", {})
    if config is None and fmt in UNCHECKED_FORMATS:  # an old model saved without a config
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


def _check_shapes(state: Mapping[str, Any], want: Mapping[str, tuple[int, ...]], path: Path) -> None:
    missing, extra = sorted(want.keys() - state.keys()), sorted(state.keys() - want.keys())
    if missing or extra:
        raise ValueError(f"model file {path} does not fit this LearnedRisk: missing tensors {missing}, "
                         f"unexpected tensors {_short.repr(extra)}")
    for name, shape in want.items():
        if tuple(state[name].shape) != tuple(shape):
            raise ValueError(f"model file {path} does not fit this LearnedRisk: tensor {name!r} has shape "
                             f"{tuple(state[name].shape)}, the model needs {tuple(shape)}")


def _load_error(e: Exception) -> str:
    """A one-line reason from a torch.load failure. A weights-only refusal's message starts
    with advice to retry with the safe loader switched off, which is exactly what must not be
    done: keep only its paragraph naming what was refused."""
    parts = [p.strip() for p in _ANSI.sub("", str(e)).split("\n\n") if p.strip()]
    if len(parts) > 1 and parts[0].startswith("Weights only load failed"):
        parts = parts[1:]
    return f"{type(e).__name__}: {' '.join((parts[0] if parts else 'no detail').split())}"


# -- reading -----------------------------------------------------------------------------------
Shapes = Callable[[list[str], int, bool], Mapping[str, tuple[int, ...]]]
"""``(feature_names, hidden, interaction) -> {tensor name: shape}`` of the module a file describes."""


def read_model_file(path: str | Path, shapes: Shapes, allow_unchecked: bool = False) -> tuple[dict, dict]:
    """The checked content of a model file and its fields (see the module docstring).

    ``shapes`` gives the tensors the fields' module has; every check that needs no tensor
    bytes runs before ``torch.load``. Returns ``(blob, fields)``: the loaded dict and
    ``format``, ``feature_names``, ``hidden``, ``interaction``, ``config``.

    Raises
    ------
    ValueError
        Naming the file, on one line: missing or unreadable, not a torch zip archive, a
        record that unpacks to more than the file holds, a refused global or opcode in
        data.pkl, a storage whose size differs from its record or from its tensor, a field
        of the wrong type or range, an old format without ``allow_unchecked``, a tensor of
        the wrong name, shape or dtype, non-finite, or a checksum mismatch.
    """
    path = Path(path)
    bad = f"model file {path}"
    try:
        is_file = path.is_file()
    except OSError as e:  # e.g. a folder on the way that cannot be searched
        raise ValueError(f"{bad} cannot be read: {e}") from None
    if not is_file:
        raise ValueError(f"{bad} does not exist or is not a file")
    declared, storages = scan(path)
    fields = _check_blob(declared, path, allow_unchecked)
    try:
        want = shapes(fields["feature_names"], fields["hidden"], fields["interaction"])
    except (RuntimeError, ValueError, OverflowError, TypeError) as e:
        raise ValueError(f"{bad} does not fit this LearnedRisk (hidden={fields['hidden']}): {e}") from None
    state = declared["state_dict"]
    _check_shapes(state, want, path)
    _check_own_storages(state, bad)
    used = {id(t.storage) for t in state.values()}
    stray = sorted((k for k, s in storages.items() if id(s) not in used), key=int)
    if stray:  # e.g. a tensor in the _metadata of a state_dict's OrderedDict
        raise ValueError(f"{bad}: data.pkl declares storages {stray[:5]} that are no state_dict tensor's")
    # Everything torch.load will allocate is now known: the tensors of the module, each exactly
    # its record's size, no record bigger than the file.
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unzipping/unpickling problem means a bad file
        raise ValueError(
            f"{bad} is corrupt or not a LearnedRisk file ({_load_error(e)}); it is read "
            "with weights_only=True, which refuses anything but tensors and plain data"
        ) from None
    if json.dumps(_check_blob(blob, path, allow_unchecked), sort_keys=True) != json.dumps(fields, sort_keys=True):
        raise ValueError(f"{bad} is corrupt: torch.load read other fields than its data.pkl declares")
    _check_shapes(blob["state_dict"], want, path)
    _check_own_storages(blob["state_dict"], bad)
    if fields["format"] not in UNCHECKED_FORMATS:
        got = _checksum(blob)
        if blob["checksum"] != got:
            raise ValueError(f"{bad} fails its checksum (file {blob['checksum']!r}, content {got!r}): it is "
                             "corrupt or was modified")
    return blob, fields


# -- decomposed models (format 5) --------------------------------------------------------------
DECOMPOSED_FORMAT = 5
"""Format of :class:`risk.decomposed.DecomposedRisk` files (``kind: "pairs"``)."""
MAX_KNOTS, MAX_MEMBERS, MAX_PAIRS = 256, 1024, 64
"""Bounds a decomposed model file may declare: knots per curve or pair axis, ensemble
members, pairs; with them no file can ask for more than a few hundred MB before its tensors
are read."""
_DECOMPOSED_FIELDS = frozenset({"format", "kind", "feature_names", "knots", "pairs", "pair_knots", "members",
                                "dispersion", "config", "state_dict", "checksum"})


def _decomposed_checksum(blob: Mapping[str, Any]) -> str:
    """sha256 over every field but the tensors and the checksum (canonical JSON), then the
    tensors as :func:`_checksum` hashes them."""
    h = hashlib.sha256()
    ident = {k: blob[k] for k in sorted(_DECOMPOSED_FIELDS - {"state_dict", "checksum"})}
    h.update(json.dumps(ident, sort_keys=True).encode())
    state = blob["state_dict"]
    _check_own_storages(state, "checksum")
    for name in sorted(state):
        t = state[name].detach()
        raw = torch.empty(0, dtype=torch.uint8).set_(t.untyped_storage())
        h.update(b"\0" + json.dumps([name, str(t.dtype), list(t.shape)]).encode() + b"\0")
        h.update(raw.numpy())
    return h.hexdigest()


def _knot_list(v: Any, where: str, bad: str) -> list[float]:
    if (not isinstance(v, list) or not 1 <= len(v) <= MAX_KNOTS
            or not all(type(x) is float and math.isfinite(x) for x in v)
            or any(b <= a for a, b in zip(v, v[1:]))):
        raise ValueError(f"{bad}: {where} must be a list of 1..{MAX_KNOTS} finite, strictly increasing floats, "
                         f"got {_short.repr(v)}")
    return v


def _check_decomposed(blob: Any, path: Path) -> dict[str, Any]:
    """Fields of a format-5 file, type- and consistency-checked (ValueError naming the key)."""
    bad = f"model file {path}"
    if not isinstance(blob, dict):
        raise ValueError(f"{bad} is not a model file: it holds a {type(blob).__name__}, not a dict")
    missing, extra = sorted(_DECOMPOSED_FIELDS - blob.keys()), sorted(map(str, blob.keys() - _DECOMPOSED_FIELDS))
    if missing or extra:
        raise ValueError(f"{bad} (format {DECOMPOSED_FORMAT}): missing fields {missing}, unknown fields {extra}")
    from .decomposed import KIND

    if blob["kind"] != KIND:
        raise ValueError(f"{bad}: kind must be {KIND!r}, got {_short.repr(blob['kind'])}")
    if not isinstance(blob["checksum"], str) or not _HEX64.fullmatch(blob["checksum"]):
        raise ValueError(f"{bad}: checksum must be a str of 64 hex digits (sha256)")
    names = blob["feature_names"]
    if (not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names)
            or len(set(names)) != len(names)):
        raise ValueError(f"{bad}: feature_names must be a non-empty list of distinct str, got {_short.repr(names)}")
    unknown = [n for n in names if n not in FEATURE_NAMES and n not in EXTRA_FEATURES]
    if unknown:
        raise ValueError(f"{bad}: feature_names has unknown features {_short.repr(unknown)}")
    knots = blob["knots"]
    if not isinstance(knots, list) or len(knots) != len(names):
        raise ValueError(f"{bad}: knots must hold one list per feature ({len(names)})")
    for n, k in zip(names, knots):
        _knot_list(k, f"knots of {n!r}", bad)
    members = blob["members"]
    if type(members) is not int or not 1 <= members <= MAX_MEMBERS:
        raise ValueError(f"{bad}: members must be an int in 1..{MAX_MEMBERS}, got {_short.repr(members)}")
    disp = blob["dispersion"]
    if type(disp) is not float or not 0.0 <= disp < 1.0:
        raise ValueError(f"{bad}: dispersion must be a float in [0, 1), got {_short.repr(disp)}")
    pairs, pk = blob["pairs"], blob["pair_knots"]
    if not isinstance(pairs, list) or len(pairs) > MAX_PAIRS or not isinstance(pk, list) or len(pk) != len(pairs):
        raise ValueError(f"{bad}: pairs must be a list of at most {MAX_PAIRS}, with one pair_knots entry each")
    seen = set()
    for i, (p, kk) in enumerate(zip(pairs, pk)):
        if (not isinstance(p, list) or len(p) != 2 or not all(isinstance(x, str) for x in p)
                or p[0] not in names or p[1] not in names or p[0] == p[1]
                or names.index(p[0]) > names.index(p[1]) or tuple(p) in seen):
            raise ValueError(f"{bad}: pairs[{i}] = {_short.repr(p)} must name two distinct features of "
                             "feature_names in their order, once")
        seen.add(tuple(p))
        if not isinstance(kk, list) or len(kk) != 2:
            raise ValueError(f"{bad}: pair_knots[{i}] must be two knot lists")
        for axis, n, k in zip("ab", p, kk):
            _knot_list(k, f"pair_knots[{i}] ({axis}, {n!r})", bad)
            if not set(np.round(k, 9)).issubset(set(np.round(knots[names.index(n)], 9))):
                raise ValueError(f"{bad}: pair_knots[{i}] of {n!r} must be among the curve's knots")
    config = blob["config"]
    if not isinstance(config, dict):
        raise ValueError(f"{bad}: config must be a dict, got {type(config).__name__}")
    try:
        _check_plain(config, f"{bad}: config")
    except RecursionError:
        raise ValueError(f"{bad}: config is nested too deeply") from None
    state = blob["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) for k in state):
        raise ValueError(f"{bad}: state_dict must be a dict of named tensors")
    _check_tensors(state, bad)
    want = {f"curve.{i}": (members, len(k)) for i, k in enumerate(knots)}
    for i, (ka, kb) in enumerate(pk):
        want[f"pair.{i}"] = (members, len(ka), len(kb))
        want[f"support.{i}"] = (len(ka), len(kb))
    _check_shapes(state, want, path)
    return {k: blob[k] for k in _DECOMPOSED_FIELDS - {"state_dict"}}


def write_blob(blob: Mapping[str, Any], path: Path) -> None:
    """``torch.save`` a model blob to ``path`` atomically: serialised in memory (torch names
    the archive inside the zip after the file it writes, and a temporary name would make the
    bytes differ per save), written to a temporary name unique to this process and call
    (``.<name>.<pid>.<random>.tmp``: two savers never share one, a crashed writer's leftover
    is never picked up), fsynced, renamed onto ``path``; the temporary file is removed on any
    failure. ValueError naming the path when it cannot be written."""
    import os
    import uuid

    buf = io.BytesIO()
    torch.save(dict(blob), buf)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(buf.getbuffer())
            fh.flush()
            os.fsync(fh.fileno())  # the data is on disk before the rename makes it the model
        tmp.replace(path)
    except OSError as e:
        raise ValueError(f"cannot save the model to {path}: {e}") from e
    finally:
        tmp.unlink(missing_ok=True)  # gone after a successful rename, removed otherwise


def write_decomposed(model, path: str | Path) -> None:
    """Write a :class:`risk.decomposed.DecomposedRisk` atomically (format 5, checksummed).

    Raises ValueError naming the path if it is a folder, its folder is missing, or it
    cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"cannot save the model to {path}: it is a directory")
    if not path.parent.is_dir():
        raise ValueError(f"cannot save the model to {path}: folder {path.parent} does not exist")
    state: dict[str, torch.Tensor] = {}
    for i, c in enumerate(model.curves):
        state[f"curve.{i}"] = torch.tensor(np.asarray(c, dtype=np.float64))
    for i, name in enumerate(model.pair_names):
        _, _, table, support = model.pair_table(name)
        state[f"pair.{i}"] = torch.tensor(np.asarray(table, dtype=np.float64))
        state[f"support.{i}"] = torch.tensor(np.asarray(support, dtype=np.float64))
    blob: dict[str, Any] = {
        "format": DECOMPOSED_FORMAT,
        "kind": model.kind,
        "feature_names": list(model.feature_names),
        "knots": [[float(x) for x in k] for k in model.knots],
        "pairs": [list(p) for p in model.pairs],
        "pair_knots": [[[float(x) for x in model.pair_table(n)[0]], [float(x) for x in model.pair_table(n)[1]]]
                       for n in model.pair_names],
        "members": int(model.members),
        "dispersion": float(model.dispersion),
        "config": _plain(model.config),
        "state_dict": state,
    }
    blob["checksum"] = _decomposed_checksum(blob)
    _check_decomposed(blob, path)  # never write what would not load
    write_blob(blob, path)


def file_format(path: str | Path) -> int:
    """The ``format`` a model file declares (read without unpickling); ValueError naming the
    file if it is missing, not a model file, or declares none."""
    path = Path(path)
    try:
        is_file = path.is_file()
    except OSError as e:
        raise ValueError(f"model file {path} cannot be read: {e}") from None
    if not is_file:
        raise ValueError(f"model file {path} does not exist or is not a file")
    declared, _ = scan(path)
    fmt = declared.get("format") if isinstance(declared, dict) else None
    if type(fmt) is not int:
        raise ValueError(f"model file {path} declares no format")
    return fmt


def read_decomposed(path: str | Path, cls):
    """Read a format-5 file into ``cls`` (:class:`risk.decomposed.DecomposedRisk`): the
    fields and tensor shapes are checked from data.pkl before torch reads anything, then
    ``torch.load(weights_only=True)``, the checksum, and the model's own checks (hazards
    finite and >= 0). ValueError naming the file on any failure."""
    path = Path(path)
    bad = f"model file {path}"
    declared, storages = scan(path)
    if not isinstance(declared, dict) or declared.get("format") != DECOMPOSED_FORMAT:
        raise ValueError(f"{bad} is not a format {DECOMPOSED_FORMAT} (decomposed) model file")
    _check_decomposed(declared, path)
    _check_own_storages(declared["state_dict"], bad)
    used = {id(t.storage) for t in declared["state_dict"].values()}
    if any(id(s) not in used for s in storages.values()):
        raise ValueError(f"{bad}: data.pkl declares storages that are no state_dict tensor's")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unzipping/unpickling problem means a bad file
        raise ValueError(f"{bad} is corrupt ({_load_error(e)})") from None
    fields = _check_decomposed(blob, path)
    if json.dumps(fields, sort_keys=True) != json.dumps(_check_decomposed(declared, path), sort_keys=True):
        raise ValueError(f"{bad} is corrupt: torch.load read other fields than its data.pkl declares")
    got = _decomposed_checksum(blob)
    if blob["checksum"] != got:
        raise ValueError(f"{bad} fails its checksum (file {blob['checksum']!r}, content {got!r}): it is corrupt or "
                         "was modified")
    st = blob["state_dict"]
    n = len(blob["pairs"])
    try:
        return cls(blob["feature_names"], blob["knots"], [st[f"curve.{i}"].numpy() for i in range(len(blob["knots"]))],
                   [tuple(p) for p in blob["pairs"]], [tuple(k) for k in blob["pair_knots"]],
                   [st[f"pair.{i}"].numpy() for i in range(n)], [st[f"support.{i}"].numpy() > 0.5 for i in range(n)],
                   blob["config"], blob["dispersion"])
    except ValueError as e:
        raise ValueError(f"{bad}: {e}") from None
