"""Files that are read, not trusted (hardening issue 26, rows 3, 4, 6, 7, 8, 12, 13 and 16):
model files checked before anything in them is allocated or run, and trial shards and their
plan checked field by field. Every refusal is one exception of the documented class, on one
line, naming the file and the field. Models and shards are built in memory: no simulation."""

import json
import struct
import tracemalloc
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from risk import FEATURE_NAMES, learned
from risk.learned import MODEL_FORMAT, LearnedRisk
from training.shards import (
    PLAN_FILE,
    ShardError,
    ShardPlan,
    Trials,
    load_trials,
    read_shard,
    shard_name,
    write_shard,
)

ROOT = Path(__file__).resolve().parents[1]


# -- model files -----------------------------------------------------------------------------------
def _model(interaction: bool = False, hidden: int = 16) -> LearnedRisk:
    """A model with random (not initial) weights, so a lost or changed tensor would show."""
    m = LearnedRisk(hidden=hidden, interaction=interaction, mean=np.linspace(0, 1, 6), std=np.linspace(1, 2, 6),
                    config={"scene_hash": "abc"})
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=gen))
    return m


def _features(n: int = 40) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.uniform([0.2, 0, 0, 0, 0, 0], [2.5, 1, 2, np.pi, 25, 3], size=(n, 6))


def _one_line_naming(err: pytest.ExceptionInfo, path: Path, *parts: str) -> str:
    msg = str(err.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    for p in parts:
        assert p in msg, (p, msg)
    return msg


class _TorchLoadReached(BaseException):
    """torch.load was called: the file was not refused before torch allocated its storages.
    A BaseException, so no ``except Exception`` turns it into a ValueError."""


@pytest.fixture
def no_torch_load(monkeypatch):
    def refuse(*a, **k):
        raise _TorchLoadReached("torch.load was reached")

    monkeypatch.setattr(torch, "load", refuse)


def _entries(f: Path) -> list[tuple[str, bytes]]:
    with zipfile.ZipFile(f) as z:
        return [(i.filename, z.read(i)) for i in z.infolist()]


def _write_zip(f: Path, entries: list[tuple]) -> None:
    """A zip of ``(name, data)`` (stored) or ``(name, raw, method, crc, size)`` entries,
    written by hand, so a record can be deflated the way a hostile file would be."""
    out, central = bytearray(), bytearray()
    for e in entries:
        name, raw, method, crc, size = e if len(e) == 5 else (e[0], e[1], 0, zlib.crc32(e[1]), len(e[1]))
        n = name.encode()
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, method, 0, 0x21, crc, len(raw), size,
                               len(n), 0, 0, 0, 0, 0, len(out)) + n
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc, len(raw), size, len(n), 0) + n + raw
    cd = len(out)
    out += central + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(entries), len(entries), len(central), cd, 0)
    f.write_bytes(bytes(out))


def _set_numel(pkl: bytes, key: str, numel: int) -> bytes:
    """data.pkl with storage ``key``'s declared element count set to ``numel`` (the int that
    follows the key's string in its persistent id)."""
    import pickletools

    ops = list(pickletools.genops(pkl))
    for i, (op, arg, _) in enumerate(ops):
        if op.name == "BINUNICODE" and arg == key:
            for op2, _arg2, pos2 in ops[i + 1 :]:
                if op2.name in ("BININT", "BININT1", "BININT2"):
                    end = pos2 + 1 + {"BININT": 4, "BININT1": 1, "BININT2": 2}[op2.name]
                    return pkl[:pos2] + b"J" + struct.pack("<i", numel) + pkl[end:]
    raise AssertionError(f"no storage {key} in data.pkl")


def _w2_record(entries) -> tuple[int, str]:
    """(index, storage key) of heads.w2's record (6 * 16 * 16 float32 = 6144 bytes)."""
    (i,) = [i for i, (n, d) in enumerate(entries) if "/data/" in n and len(d) == 6 * 16 * 16 * 4]
    return i, entries[i][0].rsplit("/", 1)[1]


def _giant_numel_entries(tmp_path):
    """The zip entries of a saved model whose data.pkl declares 5e8 elements for the storage
    of one weight, and that record's index."""
    good = tmp_path / "good.pt"
    _model().save(good)
    entries = _entries(good)
    i, key = _w2_record(entries)
    pkl_i = next(j for j, (n, _) in enumerate(entries) if n.endswith("/data.pkl"))
    entries[pkl_i] = (entries[pkl_i][0], _set_numel(entries[pkl_i][1], key, 500_000_000))
    return entries, i, key


def test_row3_a_deflated_giant_storage_is_refused_before_torch_allocates(tmp_path, no_torch_load):
    """Issue 26 row 3: a real model.pt whose heads.w2 storage declares 5e8 elements, its
    record (the weights, then zeros to 2 GB) deflated: a 2 MB file with a valid checksum
    (over the (6, 16, 16) view) made torch allocate 2.3 GB. Now refused from the zip's
    directory, naming the record, before torch.load and with a few MB of Python memory."""
    entries, i, key = _giant_numel_entries(tmp_path)
    size, mb = 500_000_000 * 4, 1 << 20
    first = entries[i][1] + bytes(mb - len(entries[i][1]))
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = co.compress(first) + co.flush(zlib.Z_FULL_FLUSH)
    zeros = co.compress(bytes(mb)) + co.flush(zlib.Z_FULL_FLUSH)  # each further MB of zeros: these bytes
    n_full, rest = divmod(size, mb)
    raw = head + zeros * (n_full - 1) + co.compress(bytes(rest)) + co.flush()
    crc = zlib.crc32(first)
    block = bytes(mb)
    for _ in range(n_full - 1):
        crc = zlib.crc32(block, crc)
    crc = zlib.crc32(bytes(rest), crc)
    entries[i] = (entries[i][0], raw, 8, crc, size)
    bad = tmp_path / "model.pt"
    _write_zip(bad, entries)
    assert bad.stat().st_size < 3 * mb
    tracemalloc.start()
    try:
        with pytest.raises(ValueError) as err:
            LearnedRisk.load(bad)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _one_line_naming(err, bad, f"zip entry {entries[i][0]} unpacks to {size} bytes", "more than the whole file")
    assert peak < 20 * mb


def test_row3_a_storage_bigger_than_its_record_is_refused_before_torch_load(tmp_path, no_torch_load):
    """Issue 26 row 3: data.pkl declaring 5e8 elements for a 6144-byte record is refused from
    the sizes alone, naming the storage and the record."""
    entries, i, key = _giant_numel_entries(tmp_path)
    bad = tmp_path / "model.pt"
    _write_zip(bad, entries)
    with pytest.raises(ValueError) as err:
        LearnedRisk.load(bad)
    _one_line_naming(err, bad, f"storage {key} in data.pkl declares 500000000 torch.float32 elements",
                     f"its record {entries[i][0]} holds 6144 bytes")


def test_row3_a_tensor_viewing_a_bigger_storage_is_refused(tmp_path):
    """Issue 26 row 3: heads.w2 as a (6, 16, 16) view into a storage one element longer
    (record and declared size agree): the checksum over the view was valid and the extra
    bytes loaded unseen. Now the tensor must fill its storage: what is loaded is exactly
    what the checksum covers."""
    good = tmp_path / "good.pt"
    _model().save(good)
    entries = _entries(good)
    i, key = _w2_record(entries)
    pkl_i = next(j for j, (n, _) in enumerate(entries) if n.endswith("/data.pkl"))
    entries[pkl_i] = (entries[pkl_i][0], _set_numel(entries[pkl_i][1], key, 6 * 16 * 16 + 1))
    entries[i] = (entries[i][0], entries[i][1] + b"\x7f\x7f\x7f\x7f")
    bad = tmp_path / "model.pt"
    _write_zip(bad, entries)
    with pytest.raises(ValueError) as err:
        LearnedRisk.load(bad)
    _one_line_naming(err, bad, "tensor 'heads.w2' of shape (6, 16, 16) is a view into a storage of 1537 elements")


def _resave(src: Path, dst: Path, change) -> None:
    blob = torch.load(src, weights_only=True)
    change(blob)
    torch.save(blob, dst)


@pytest.mark.parametrize("fmt", [2, 3])
def test_row4_old_formats_load_only_on_request_with_a_warning(tmp_path, fmt):
    """Issue 26 row 4: a model file rewritten as format 3 (checksum dropped) loaded silently,
    so any weight in it could be changed unnoticed. Now formats 2 and 3 are refused unless
    ``allow_unchecked=True``, which loads them with a UserWarning; format 4 (what save
    writes) loads without the opt-in and without a warning."""
    m = _model(interaction=fmt == 3)
    good = tmp_path / "model.pt"
    m.save(good)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(LearnedRisk.load(good).risk(_features()), m.risk(_features()))
    old = tmp_path / "old.pt"

    def downgrade(b):
        b["format"] = fmt
        del b["checksum"]
        if fmt == 2:
            del b["interaction"]

    _resave(good, old, downgrade)
    with pytest.raises(ValueError) as err:
        LearnedRisk.load(old)
    _one_line_naming(err, old, f"is format {fmt}", "allow_unchecked=True")
    with pytest.warns(UserWarning, match=f"model file .*old.pt is format {fmt}, which has no checksum"):
        m2 = LearnedRisk.load(old, allow_unchecked=True)
    np.testing.assert_array_equal(m2.risk(_features()), m.risk(_features()))


def test_row4_docs_say_the_checksum_is_not_a_signature(tmp_path):
    """Issue 26 row 4: a weight altered and the checksum recomputed loads (as it must: the
    checksum detects accidents, anyone can recompute it). The docstring and docs/usage.md
    now say so plainly, and that the protection against code is the weights-only reading."""
    good, bad = tmp_path / "model.pt", tmp_path / "altered.pt"
    _model().save(good)

    def alter(b):
        b["state_dict"]["heads.b3"].add_(1.0)
        b["checksum"] = learned._checksum(b)

    _resave(good, bad, alter)
    assert not np.array_equal(LearnedRisk.load(bad).risk(_features()), LearnedRisk.load(good).risk(_features()))
    doc = " ".join(LearnedRisk.load.__doc__.split())
    usage = " ".join((ROOT / "docs" / "usage.md").read_text().split())
    for text in (doc, usage):
        assert "not a signature" in text and "allow_unchecked=True" in text
        assert "weights-only" in text and "recompute" in text


@pytest.mark.parametrize("hidden", [2**70, 2**40, 4097])
def test_row12_hidden_out_of_range_is_a_value_error_naming_the_field(tmp_path, hidden):
    """Issue 26 row 12: ``hidden=2**70`` under a recomputed checksum gave a TypeError out of
    LearnedRisk.load (documented to raise ValueError; evaluate.py printed a C++ traceback).
    Now every scalar field is range-checked first: hidden in 1..4096."""
    good, bad = tmp_path / "model.pt", tmp_path / "wide.pt"
    _model().save(good)

    def widen(b):
        b["hidden"] = hidden
        b["checksum"] = learned._checksum(b)

    _resave(good, bad, widen)
    with pytest.raises(ValueError) as err:
        LearnedRisk.load(bad)
    assert type(err.value) is ValueError
    _one_line_naming(err, bad, f"hidden must be a positive int up to 4096, got {hidden}")


@pytest.mark.parametrize("checksum", ["abc", 7, "0" * 63 + "G"])
def test_row12_checksum_field_must_be_a_sha256_digest(tmp_path, checksum):
    """Issue 26 row 12: the checksum field too is type- and form-checked, naming it."""
    good, bad = tmp_path / "model.pt", tmp_path / "sum.pt"
    _model().save(good)
    _resave(good, bad, lambda b: b.__setitem__("checksum", checksum))
    with pytest.raises(ValueError) as err:
        LearnedRisk.load(bad)
    _one_line_naming(err, bad, "checksum must be a str of 64 hex digits")


class _Eval:
    def __reduce__(self):
        return eval, ("__import__('os').getpid()",)


class _System:
    def __reduce__(self):
        import os

        return os.system, ("true",)


@pytest.mark.parametrize("payload,name", [(_Eval, "builtins.eval"), (_System, "posix.system")])
def test_row16_a_refused_global_is_named_in_one_line(tmp_path, no_torch_load, payload, name):
    """Issue 26 row 16: a model file whose pickle REDUCEs builtins.eval gave torch's generic
    paragraph, not the refused global. Now one line naming it, without torch's advice (and
    before torch.load)."""
    m = _model()
    blob = {"format": MODEL_FORMAT, "feature_names": list(FEATURE_NAMES), "hidden": 16, "interaction": False,
            "state_dict": {k: v.clone() for k, v in m.state_dict().items()}, "config": {"note": payload()},
            "checksum": "0" * 64}
    f = tmp_path / "evil.pt"
    torch.save(blob, f)
    with pytest.raises(ValueError) as err:
        LearnedRisk.load(f)
    msg = _one_line_naming(err, f, f"model file {f}: refused global {name} in data.pkl")
    assert "Weights only load failed" not in msg and "weights_only=False" not in msg


# -- trial shards and plans ------------------------------------------------------------------------
CELLS = [[0, 0, 1], [1, 0, 1], [2, 1, 1]]  # every planned path here: 3 states


def _collection(d: Path, paths: int = 2, trials: int = 4, shard_trials: int = 2) -> Path:
    """A collection folder as collect_trials writes it (plan.json, shards tied to it), with
    made-up outcomes: 8 trials in 4 shards by default."""
    d.mkdir(parents=True)
    plan = {"config": {"seed": 3, "shard_trials": shard_trials}, "code_version": "test",
            "paths": [{"path_id": i, "split": "train", "family": "walk", "trials": trials, "cells": CELLS}
                      for i in range(paths)]}
    (d / PLAN_FILE).write_text(json.dumps(plan))
    sp = ShardPlan.from_plan(json.loads((d / PLAN_FILE).read_text()))
    rng = np.random.default_rng(0)
    for s, jobs in enumerate(sp.shards):
        n, L = len(jobs), len(CELLS)
        fail = np.where(jobs[:, 2] % 2 == 0, -1, 1)
        t = Trials(job=jobs[:, 0], path_id=jobs[:, 1], seed=jobs[:, 3], fail=fail,
                   reason=np.array(["" if f < 0 else "stuck" for f in fail]), length=np.full(n, L),
                   cells=np.tile(np.array(CELLS, dtype=np.int64), (n, 1)), features=rng.uniform(size=(n * L, 6)))
        write_shard(d / shard_name(s), t, {"collect_hash": "h", "shard": s, "jobs": jobs[:, 0].tolist(),
                                           "plan_hash": sp.hash})
    return d


def _shard_error(d: Path, *parts: str, **kw) -> str:
    with pytest.raises(ShardError) as err:
        load_trials(d, **kw)
    msg = str(err.value)
    assert "\n" not in msg, msg
    for p in parts:
        assert p in msg, (p, msg)
    return msg


def test_row6_a_missing_shard_is_refused_by_name_unless_partial_is_asked_for(tmp_path):
    """Issue 26 row 6: with a middle shard deleted, load_trials returned 6 of the 8 planned
    trials without a word. Now the folder is refused naming the missing shard; a caller that
    wants the partial set passes allow_partial=True."""
    d = _collection(tmp_path / "trials")
    assert len(load_trials(d)[0]) == 8
    (d / "shard_00002.npz").unlink()
    _shard_error(d, f"{d} is incomplete", "1 of its 4 planned shards are missing (shard_00002.npz)",
                 "allow_partial=True")
    trials, metas = load_trials(d, allow_partial=True)
    assert len(trials) == 6 and [m["shard"] for m in metas] == [0, 1, 3]


def _rewrite(d: Path, index: int, change) -> Path:
    """Shard ``index`` rewritten with ``change(trials)`` applied and its metadata kept."""
    f = d / shard_name(index)
    t, meta = read_shard(f)
    change(t)
    write_shard(f, t, meta)
    return f


@pytest.mark.parametrize("fail", [-7, -2, 3])
def test_row7_a_failing_state_out_of_range_is_refused(tmp_path, fail):
    """Issue 26 row 7: a shard rewritten with fail=-7 (metadata kept) was counted as a
    success (ECE 0.36 -> 0.86). Now fail must be in -1..length-1, naming shard and field."""
    d = _collection(tmp_path / "trials")
    f = _rewrite(d, 1, lambda t: t.fail.__setitem__(0, fail))
    _shard_error(d, f"shard {f} is corrupt: fail of trial 0 is {fail}, outside -1..2")


@pytest.mark.parametrize("fail,reason,message", [
    (-1, "stuck", "reason of trial 1 is 'stuck', but the trial succeeded"),
    (1, "", "reason of trial 1 is '', not one of"),
    (1, "gremlins", "reason of trial 1 is 'gremlins', not one of"),
])
def test_row7_reasons_must_match_the_outcome(tmp_path, fail, reason, message):
    """Issue 26 row 7: reasons are checked too: none for a success, one of
    envs.FAILURE_REASONS for a failure."""
    d = _collection(tmp_path / "trials")

    def change(t):
        t.fail[1] = fail
        t.reason = np.array([t.reason[0], reason])

    f = _rewrite(d, 0, change)
    _shard_error(d, f"shard {f} is corrupt: {message}")


@pytest.mark.parametrize("case,message", [
    ("cells_99999", "cells of trial 0 (job 2, 3 states) are not the 3 cells of path 0"),
    ("float_cells", "cells must be a 2-D integer array (states x grid dimensions), got float64"),
    ("string_features", "features must be a 2-D float array of 6 columns"),
    ("three_features", "features must be a 2-D float array of 6 columns (distance, "),
    ("nan_features", "features hold NaN or inf in row 4"),
    ("float_fail", "fail must be a 1-D integer array, got float64"),
    ("2d_reason", "reason must be a 1-D str array"),
])
def test_row8_every_array_is_dtype_shape_and_range_checked(tmp_path, case, message):
    """Issue 26 row 8: cells 99999 or float cells were accepted silently; string or 3-column
    features ended in TypeError / numpy concatenate tracebacks that named no file. Now each
    is a ShardError naming the shard and the field."""
    d = _collection(tmp_path / "trials")
    changes = {
        "cells_99999": lambda t: t.cells.__setitem__((1, 0), 99999),
        "float_cells": lambda t: setattr(t, "cells", t.cells.astype(float)),
        "string_features": lambda t: setattr(t, "features", t.features.astype(str)),
        "three_features": lambda t: setattr(t, "features", t.features[:, :3]),
        "nan_features": lambda t: t.features.__setitem__((4, 2), np.nan),
        "float_fail": lambda t: setattr(t, "fail", t.fail.astype(float)),
        "2d_reason": lambda t: setattr(t, "reason", t.reason[:, None]),
    }
    f = _rewrite(d, 1, changes[case])
    _shard_error(d, f"shard {f} is corrupt: {message}")


def test_row8_cells_are_checked_without_a_plan_too(tmp_path):
    """Issue 26 row 8: in a folder without plan.json (no path to compare to) cells must
    still be non-negative integers."""
    n = 2
    t = Trials(job=np.arange(n), path_id=np.zeros(n, int), seed=np.arange(n), fail=np.full(n, -1),
               reason=np.array(["", ""]), length=np.full(n, 2), cells=np.zeros((2 * n, 3), int),
               features=np.ones((2 * n, 6)))
    t.cells[3, 1] = -5
    write_shard(tmp_path / "shard_00000.npz", t, {"collect_hash": "h"})
    _shard_error(tmp_path, "shard_00000.npz is corrupt: cells hold a negative index (-5) in row 3")


@pytest.mark.parametrize("change,field", [
    (lambda p: p["config"].__setitem__("shard_trials", 0), "config.shard_trials must be an int >= 1, got 0"),
    (lambda p: p["config"].__setitem__("shard_trials", -1), "config.shard_trials must be an int >= 1, got -1"),
    (lambda p: p["config"].__setitem__("shard_trials", "2"), "config.shard_trials must be an int >= 1, got '2'"),
    (lambda p: p["config"].__setitem__("shard_trials", True), "config.shard_trials must be an int >= 1, got True"),
    (lambda p: p["config"].__setitem__("seed", -1), "config.seed must be an int >= 0, got -1"),
    (lambda p: p["config"].pop("seed"), "config.seed must be an int >= 0, got None"),
    (lambda p: p.__setitem__("paths", {}), "paths must be a list"),
    (lambda p: p["paths"][1].__setitem__("path_id", 0), "paths[1].path_id must be an int >= 0 that no other"),
    (lambda p: p["paths"][0].__setitem__("trials", 2.0), "paths[0].trials must be an int >= 0, got 2.0"),
    (lambda p: p["paths"][0].__setitem__("cells", [[0, 0], [1]]), "paths[0].cells must be a non-empty list"),
])
def test_row13_a_bad_plan_is_refused_naming_the_file_and_field(tmp_path, change, field):
    """Issue 26 row 13: plan.json with shard_trials 0 gave "range() arg 3 must not be zero",
    with -1 "shards shard_00000.npz to shard_-0001.npz". Now every field of the plan is
    type- and range-checked, naming plan.json and the field."""
    d = _collection(tmp_path / "trials")
    plan = json.loads((d / PLAN_FILE).read_text())
    change(plan)
    (d / PLAN_FILE).write_text(json.dumps(plan))
    _shard_error(d, f"{d / PLAN_FILE}: plan is corrupt: {field}")
