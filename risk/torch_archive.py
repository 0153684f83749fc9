"""What a ``torch.save`` zip archive declares, read without unpickling or allocating anything.

:func:`scan` reads the zip's directory and its ``data.pkl`` and returns the pickled object
with every tensor as a :class:`TensorRef` (storage, offset, shape, strides: no bytes). The
pickle is walked opcode by opcode (``pickletools.genops``, which only decodes) by a small
stack machine that knows what ``torch.save`` writes for a dict of plain data and tensors:
plain data, the memo, ``collections.OrderedDict``, ``torch._utils._rebuild_tensor_v2`` and the
storage types. Nothing is imported or called; any other global is refused by name.

Sizes are checked before anything is read for a tensor: no zip record may unpack to more
bytes than the whole file holds (a deflated record is how a 2 MB file asks ``torch.load`` for
gigabytes), and every storage must declare exactly the bytes its record holds. Every error is
a ValueError naming the file, on one line.
"""

from __future__ import annotations

import _compat_pickle
import dataclasses
import pickletools
import re
import reprlib
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import torch

__all__ = ["TensorRef", "scan"]

_STORAGE_KEY = re.compile(r"[0-9]{1,9}")
_MAX_NODES = 1_000_000  # objects data.pkl may expand to (a shared list counts at each use)
_short = reprlib.Repr()
_short.maxstring = _short.maxother = 40

_STORAGE_DTYPES: dict[str, torch.dtype] = {
    "torch.FloatStorage": torch.float32, "torch.DoubleStorage": torch.float64, "torch.HalfStorage": torch.float16,
    "torch.BFloat16Storage": torch.bfloat16, "torch.LongStorage": torch.int64, "torch.IntStorage": torch.int32,
    "torch.ShortStorage": torch.int16, "torch.CharStorage": torch.int8, "torch.ByteStorage": torch.uint8,
    "torch.BoolStorage": torch.bool,
}
_REBUILD = "torch._utils._rebuild_tensor_v2"
_ORDERED_DICT = "collections.OrderedDict"
_GLOBALS = frozenset({_REBUILD, _ORDERED_DICT, *_STORAGE_DTYPES})


class _Refused(Exception):
    """data.pkl holds something a model file never does; the message says what."""


@dataclasses.dataclass(frozen=True)
class _Global:
    name: str  # "module.qualname", one of _GLOBALS


@dataclasses.dataclass(eq=False)
class _Storage:
    key: str
    dtype: torch.dtype
    numel: int


class TensorRef:
    """A tensor as ``data.pkl`` declares it (storage, offset, shape, strides), before any of its
    bytes are read; it answers what the checks ask of a tensor (shape, dtype, stride...)."""

    layout = torch.strided

    def __init__(self, storage: _Storage, offset: int, shape: tuple[int, ...], stride: tuple[int, ...]):
        self.storage, self.offset, self.shape, self._stride = storage, offset, shape, stride
        self.dtype = storage.dtype

    def stride(self) -> tuple[int, ...]:
        return self._stride

    def is_floating_point(self) -> bool:
        return self.dtype.is_floating_point


def _is_count(x: Any) -> bool:
    return type(x) is int and x >= 0


def _rebuild(args: tuple) -> TensorRef:
    """``_rebuild_tensor_v2(storage, offset, size, stride, requires_grad, hooks[, metadata])``
    as torch.save writes it for a plain tensor (no hooks, no metadata)."""
    if len(args) in (6, 7):
        storage, offset, size, stride, grad, hooks = args[:6]
        meta = args[6] if len(args) == 7 else None
        if (isinstance(storage, _Storage) and _is_count(offset) and isinstance(size, tuple)
                and isinstance(stride, tuple) and len(size) == len(stride)
                and all(map(_is_count, size)) and all(map(_is_count, stride)) and type(grad) is bool
                and type(hooks) is OrderedDict and not hooks and (meta is None or meta == {})):
            return TensorRef(storage, offset, size, stride)
    raise _Refused(f"data.pkl rebuilds a tensor from {_short.repr(args)}, not a plain tensor's arguments")


def _unpickle(data: bytes) -> tuple[Any, dict[str, _Storage]]:
    """The object the pickle ``data`` describes, tensors as :class:`TensorRef`, and its storages
    by key. Only the opcodes of plain data, memo, globals of :data:`_GLOBALS`, REDUCE of
    the tensor rebuild and ``OrderedDict()``, BUILD of an OrderedDict (a state_dict's
    ``_metadata``) and storage persistent ids are known; nothing is imported or called."""
    stack: list[Any] = []
    marks: list[int] = []
    memo: dict[int, Any] = {}
    storages: dict[str, _Storage] = {}

    def pop_mark() -> list[Any]:
        i = marks.pop()
        items = stack[i:]
        del stack[i:]
        return items

    def pop(n: int) -> list[Any]:
        if len(stack) - (marks[-1] if marks else 0) < n:
            raise IndexError("the pickle stack is short")
        items = stack[len(stack) - n :]
        del stack[len(stack) - n :]
        return items

    proto = 0

    def push_global(module: str, name: str) -> None:
        if proto < 3:  # Python 2 names, as pickle's fix_imports reads them (__builtin__ -> builtins)
            module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
            module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        name = f"{module}.{name}"
        if name not in _GLOBALS:
            raise _Refused(f"refused global {name} in data.pkl (a model file holds only tensors and plain data; "
                           "nothing from it was run)")
        stack.append(_Global(name))

    for op, arg, _pos in pickletools.genops(data):
        code = op.name
        if code == "PROTO":
            proto = arg
        elif code == "FRAME":
            continue
        elif code in ("BINUNICODE", "SHORT_BINUNICODE", "BINUNICODE8", "UNICODE", "BININT", "BININT1", "BININT2",
                    "LONG1", "LONG4", "LONG", "INT", "BINFLOAT", "FLOAT"):
            stack.append(arg)
        elif code in ("NONE", "NEWTRUE", "NEWFALSE"):
            stack.append({"NONE": None, "NEWTRUE": True, "NEWFALSE": False}[code])
        elif code == "EMPTY_DICT":
            stack.append({})
        elif code == "EMPTY_LIST":
            stack.append([])
        elif code == "EMPTY_TUPLE":
            stack.append(())
        elif code == "MARK":
            marks.append(len(stack))
        elif code == "TUPLE":
            stack.append(tuple(pop_mark()))
        elif code in ("TUPLE1", "TUPLE2", "TUPLE3"):
            stack.append(tuple(pop(int(code[-1]))))
        elif code == "LIST":
            stack.append(pop_mark())
        elif code == "DICT":
            items = pop_mark()
            stack.append(dict(zip(items[::2], items[1::2], strict=True)))
        elif code in ("APPEND", "APPENDS"):
            items = pop(1) if code == "APPEND" else pop_mark()
            if not stack or type(stack[-1]) is not list:
                raise _Refused("data.pkl appends to something that is not a list")
            stack[-1].extend(items)
        elif code in ("SETITEM", "SETITEMS"):
            items = pop(2) if code == "SETITEM" else pop_mark()
            if not stack or not isinstance(stack[-1], dict):
                raise _Refused("data.pkl sets an item of something that is not a dict")
            stack[-1].update(zip(items[::2], items[1::2], strict=True))
        elif code in ("BINPUT", "LONG_BINPUT", "PUT", "MEMOIZE"):
            memo[len(memo) if code == "MEMOIZE" else arg] = stack[-1]
        elif code in ("BINGET", "LONG_BINGET", "GET"):
            stack.append(memo[arg])
        elif code == "GLOBAL":
            module, _, name = arg.partition(" ")
            push_global(module, name)
        elif code == "STACK_GLOBAL":
            module, name = pop(2)
            if not (isinstance(module, str) and isinstance(name, str)):
                raise _Refused("data.pkl names a global by something that is not a string")
            push_global(module, name)
        elif code == "REDUCE":
            f, args = pop(2)
            if isinstance(f, _Global) and isinstance(args, tuple) and f.name == _REBUILD:
                stack.append(_rebuild(args))
            elif isinstance(f, _Global) and f.name == _ORDERED_DICT and args == ():
                stack.append(OrderedDict())
            else:
                what = f.name if isinstance(f, _Global) else type(f).__name__
                raise _Refused(f"data.pkl calls {what} with {_short.repr(args)}, which a model file never does")
        elif code == "BUILD":
            (state,) = pop(1)
            if not stack or type(stack[-1]) is not OrderedDict or not isinstance(state, dict):
                raise _Refused("data.pkl sets the state of an object other than a state_dict's OrderedDict")
            # a state_dict's _metadata (layer versions): not needed, ignored here; a storage
            # in it is refused by the caller as one no tensor uses
        elif code == "BINPERSID":
            (pid,) = pop(1)
            ok = (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and isinstance(pid[1], _Global)
                  and pid[1].name in _STORAGE_DTYPES and isinstance(pid[2], str) and _STORAGE_KEY.fullmatch(pid[2])
                  and isinstance(pid[3], str) and _is_count(pid[4]))
            if not ok:
                raise _Refused(f"data.pkl has a persistent id {_short.repr(pid)} that is not a tensor storage")
            s = _Storage(pid[2], _STORAGE_DTYPES[pid[1].name], pid[4])
            known = storages.setdefault(s.key, s)
            if (known.dtype, known.numel) != (s.dtype, s.numel):
                raise _Refused(f"data.pkl declares storage {s.key} twice, with different sizes")
            stack.append(known)
        elif code == "POP":
            pop(1)
        elif code == "POP_MARK":
            pop_mark()
        elif code == "DUP":
            stack.append(stack[-1])
        elif code == "STOP":
            if len(stack) != 1 or marks:
                raise _Refused("data.pkl does not end with one object")
            _check_nodes(stack[0])
            return stack[0], storages
        else:
            raise _Refused(f"data.pkl uses the pickle opcode {code}, which a model file never holds")
    raise _Refused("data.pkl has no STOP")  # genops stops only at STOP or raises


def _check_nodes(root: Any) -> None:
    """Refuse a structure that refers to itself or that would expand to more than
    :data:`_MAX_NODES` objects (a list holding one list twice, it holding another twice...,
    is small in the pickle and astronomically large to every check that walks it)."""
    size: dict[int, int] = {}
    open_: set[int] = set()
    containers = (dict, list, tuple)
    todo: list[tuple[Any, bool]] = [(root, False)] if isinstance(root, containers) else []
    while todo:
        obj, done = todo.pop()
        children = [*obj.keys(), *obj.values()] if isinstance(obj, dict) else list(obj)
        if done:
            n = 1 + sum(size.get(id(c), 1) for c in children)
            if n > _MAX_NODES:
                raise _Refused(f"data.pkl expands to more than {_MAX_NODES} objects (shared containers)")
            size[id(obj)] = n
            open_.discard(id(obj))
        elif id(obj) not in size:
            if id(obj) in open_:
                raise _Refused("data.pkl holds a container that contains itself")
            open_.add(id(obj))
            todo.append((obj, True))
            todo.extend((c, False) for c in children if isinstance(c, containers))


def scan(path: Path) -> tuple[Any, dict[str, _Storage]]:
    """What the model file declares (tensors as :class:`TensorRef`), from its zip directory
    and data.pkl alone; every storage checked against its record's size."""
    bad = f"model file {path}"
    not_ours = f"{bad} is corrupt or not a LearnedRisk file"
    try:
        size = path.stat().st_size
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except Exception as e:  # noqa: BLE001 - any zip problem means a bad file
        raise ValueError(f"{not_ours} (not a torch zip archive: {type(e).__name__}: {e})") from None
    names = [i.filename for i in infos]
    prefix = names[0].split("/", 1)[0] if names else ""
    if not names or any(not n.startswith(prefix + "/") for n in names):
        raise ValueError(f"{not_ours}: its zip entries are not all under one folder")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"{not_ours}: its zip holds the entry {dup} twice")
    for i in infos:
        if i.file_size > size:
            raise ValueError(f"{bad}: zip entry {i.filename} unpacks to {i.file_size} bytes, more than the whole "
                             f"file ({size} bytes): a compressed record, which torch.save never writes")
    total = sum(i.file_size for i in infos)
    if total > size:
        raise ValueError(f"{bad}: its zip entries unpack to {total} bytes, more than the whole file ({size} bytes)")
    records = dict(zip(names, infos))
    pkl = f"{prefix}/data.pkl"
    if pkl not in records:
        raise ValueError(f"{not_ours}: it has no {pkl}")
    try:
        with zipfile.ZipFile(path) as zf:
            data = zf.read(pkl)
    except Exception as e:  # noqa: BLE001 - a bad CRC, a damaged local header...
        raise ValueError(f"{not_ours} ({pkl} cannot be read: {type(e).__name__}: {e})") from None
    try:
        blob, storages = _unpickle(data)
    except _Refused as e:
        raise ValueError(f"{bad}: {e}") from None
    except Exception as e:  # noqa: BLE001 - a truncated or garbled pickle
        raise ValueError(f"{not_ours} (data.pkl is corrupt: {type(e).__name__}: {e})") from None
    for key, s in storages.items():
        rec = records.get(f"{prefix}/data/{key}")
        nbytes = s.numel * s.dtype.itemsize
        if rec is None:
            raise ValueError(f"{bad}: storage {key} of data.pkl has no record {prefix}/data/{key}")
        if rec.file_size != nbytes:
            raise ValueError(f"{bad}: storage {key} in data.pkl declares {s.numel} {s.dtype} elements ({nbytes} "
                             f"bytes), but its record {rec.filename} holds {rec.file_size} bytes")
    return blob, storages
