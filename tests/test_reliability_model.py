"""Model files of LearnedRisk are data, never code: weights-only loading, a checksum, field
and finiteness checks, and a save that fails cleanly. Each load error is a ValueError
naming the file."""

import os
import pickle
import re
import shlex
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from risk import FEATURE_NAMES, learned
from risk.learned import MODEL_FORMAT, LearnedRisk


def _model(interaction: bool = False, hidden: int = 16, seed: int = 0) -> LearnedRisk:
    """A model with random (not initial) weights and normalisation, so a round trip that
    lost or mixed up a tensor would show."""
    m = LearnedRisk(hidden=hidden, interaction=interaction, mean=np.linspace(0, 1, 6),
                    std=np.linspace(1, 2, 6), config={"scene_hash": "abc"})
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=gen))
    return m


def _blob(m: LearnedRisk, fmt: int = MODEL_FORMAT, **fields) -> dict:
    """The fields ``save`` writes, with ``fields`` overriding some; a format-4 blob gets the
    checksum of its (overridden) content, so only the check under test can refuse it."""
    blob = {"format": fmt, "feature_names": list(m.feature_names), "hidden": m.hidden,
            "interaction": m.interaction, "state_dict": {k: v.clone() for k, v in m.state_dict().items()},
            "config": {}}
    blob.update(fields)
    if fmt >= 4:
        blob["checksum"] = learned._checksum(blob)
    return blob


def _names(path: Path) -> str:
    return re.escape(str(path))


def _features(n: int = 50, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([0.2, 0, 0, 0, 0, 0], [2.5, 1, 2, np.pi, 25, 3], size=(n, 6))


class _RunsShell:
    """Unpickling this runs ``touch marker``: what a hostile model file would do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {shlex.quote(str(self.marker))}",)


@pytest.mark.parametrize("writer", ["torch.save", "pickle"])
def test_load_never_runs_code_from_the_file(tmp_path, writer):
    """A model file whose pickle would run a shell command is refused without running it
    (row 1: the command used to run, then the file was reported corrupt)."""
    marker = tmp_path / "marker"
    f = tmp_path / "evil.pt"
    # a real format-3 model file with the payload in its config: only the loader can stop it
    blob = _blob(_model(), fmt=3, config={"note": _RunsShell(marker)})
    if writer == "torch.save":
        torch.save(blob, f)
    else:
        with open(f, "wb") as fh:
            pickle.dump(blob, fh, protocol=2)
    with pytest.raises(ValueError, match=_names(f)) as err:
        LearnedRisk.load(f, allow_unchecked=True)  # the opt-in: only the loader stands in the way
    assert not marker.exists(), "loading the model file ran code from it"
    assert "weights_only=False" not in str(err.value)  # no advice to load it unsafely


@pytest.mark.parametrize("fmt", [3, MODEL_FORMAT])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_load_refuses_non_finite_tensors(tmp_path, fmt, value):
    """NaN/inf weights are refused at load, naming the file and the tensor (row 2: they
    loaded and failed later, inside planning); with format 4 even under a valid checksum."""
    m = _model()
    state = {k: v.clone() for k, v in m.state_dict().items()}
    state["heads.w2"][2, 3, 4] = value
    f = tmp_path / "nan.pt"
    torch.save(_blob(m, fmt=fmt, state_dict=state), f)
    with pytest.raises(ValueError, match=_names(f) + r".*'heads\.w2'.*NaN or inf"):
        LearnedRisk.load(f, allow_unchecked=True)


def _data_offset(raw: bytes, f: Path) -> tuple[int, int]:
    """(offset, size) in the file of the largest tensor record (heads.w2's bytes)."""
    with zipfile.ZipFile(f) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26: info.header_offset + 30])
    return info.header_offset + 30 + name_len + extra_len, info.file_size


def test_load_refuses_a_flipped_byte(tmp_path):
    """One changed byte in a tensor's data (a tiny change of one weight, still finite) is
    caught by the checksum; one in the zip structure (first local header's signature, a
    record's name in the central directory, the end-of-central-directory signature) by the
    reader. Each gives a ValueError naming the
    file, never a torch or zipfile exception (row 2: the data flip loaded silently)."""
    f = tmp_path / "model.pt"
    _model().save(f)
    raw = f.read_bytes()
    data, size = _data_offset(raw, f)
    eocd = raw.rindex(b"PK\x05\x06")
    central = struct.unpack("<I", raw[eocd + 16: eocd + 20])[0]
    where = {
        "tensor data": (data + 4 * (size // 8), 0x01),  # lowest mantissa byte of a float in the middle
        "local header signature": (0, 0xFF),
        "central directory file name": (central + 46, 0x20),  # a record's name: it is not found
        "end of central directory": (eocd, 0xFF),
    }
    for what, (pos, mask) in where.items():
        bad = tmp_path / f"flipped_{what.replace(' ', '_')}.pt"
        b = bytearray(raw)
        b[pos] ^= mask
        bad.write_bytes(bytes(b))
        with pytest.raises(ValueError, match=_names(bad)) as err:
            LearnedRisk.load(bad)
        if what == "tensor data":
            assert "checksum" in str(err.value)


def test_any_flipped_byte_is_refused_or_harmless(tmp_path):
    """A sweep over the file (every 11th byte of a small model): each flip is either refused
    with a ValueError naming the file or changes nothing the model is made of (zip padding,
    the zip's own CRC fields, torch's serialization id)."""
    m = _model(interaction=True, hidden=2)
    f = tmp_path / "small.pt"
    m.save(f)
    raw = f.read_bytes()
    ref = m.state_dict()
    bad = tmp_path / "flipped.pt"
    refused = 0
    for pos in range(0, len(raw), 11):
        b = bytearray(raw)
        b[pos] ^= 0xFF
        bad.write_bytes(bytes(b))
        try:
            m2 = LearnedRisk.load(bad)
        except ValueError as e:
            assert str(bad) in str(e), (pos, str(e))
            refused += 1
            continue
        assert (m2.feature_names, m2.hidden, m2.interaction, m2.config) == (
            m.feature_names, m.hidden, m.interaction, m.config), pos
        assert all(torch.equal(ref[k], v) for k, v in m2.state_dict().items()), pos
    assert refused > len(raw) // 11 // 4  # the sweep did hit the parts that matter


def test_save_into_missing_folder(tmp_path):
    """Row 16: a missing folder gave torch's RuntimeError; now a ValueError naming the path,
    and nothing is written."""
    target = tmp_path / "no" / "such" / "model.pt"
    with pytest.raises(ValueError, match=_names(target) + ".*does not exist"):
        _model().save(target)
    assert list(tmp_path.iterdir()) == []


def test_save_onto_a_directory(tmp_path):
    """Row 16: a target that is a directory gave an OSError after writing a ``.tmp`` that
    stayed behind; now a ValueError naming the path, and nothing is left."""
    target = tmp_path / "model.pt"
    target.mkdir()
    with pytest.raises(ValueError, match=_names(target) + ".*directory"):
        _model().save(target)
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"] and target.is_dir()
    assert list(target.iterdir()) == []


def test_save_failure_leaves_no_temp_file(tmp_path, monkeypatch):
    """A save that fails after writing its temp file (the rename fails) leaves neither the
    temp file nor a damaged model: the old file stays as it was. The temp name is the
    process's own (pid), not the shared ``model.pt.tmp``."""
    target = tmp_path / "model.pt"
    old = _model(seed=1)
    old.save(target)
    before = target.read_bytes()
    tmp_names = []

    def failing_replace(self, other):
        assert self.is_file() and self.stat().st_size > 0  # the temp file was written
        tmp_names.append(self.name)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "replace", failing_replace)
    with pytest.raises(ValueError, match=_names(target) + ".*No space left"):
        _model(seed=2).save(target)
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]
    assert target.read_bytes() == before
    assert len(tmp_names) == 1 and str(os.getpid()) in tmp_names[0] and tmp_names[0] != "model.pt.tmp"
    np.testing.assert_array_equal(LearnedRisk.load(target).risk(_features()), old.risk(_features()))


def test_save_is_deterministic(tmp_path):
    """The same model gives the same bytes (the temp name does not leak into the file)."""
    m = _model()
    m.save(tmp_path / "a.pt")
    m.save(tmp_path / "b.pt")
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()


@pytest.mark.parametrize("fmt", [3, MODEL_FORMAT])
@pytest.mark.parametrize("hidden", ["abc", True, 0, -3, 16.0, None])
def test_load_checks_hidden(tmp_path, fmt, hidden):
    """Row 16: ``hidden="abc"`` gave int()'s error without the file name (and ``True``,
    ``16.0`` were silently turned into ints); now a ValueError naming the file and field."""
    f = tmp_path / "hidden.pt"
    torch.save(_blob(_model(), fmt=fmt, hidden=hidden), f)
    with pytest.raises(ValueError, match=_names(f) + ".*hidden must be a positive int"):
        LearnedRisk.load(f, allow_unchecked=True)


@pytest.mark.parametrize(
    "fields,message",
    [
        ({"feature_names": "distance"}, "feature_names must be a non-empty list of str"),
        ({"feature_names": [1, 2]}, "feature_names must be a non-empty list of str"),
        ({"feature_names": []}, "feature_names must be a non-empty list of str"),
        ({"feature_names": ["distance", "height"]}, "unknown features"),
        ({"feature_names": ["distance", "distance"]}, "repeat a feature"),
        ({"interaction": "yes"}, "interaction must be a bool"),
        ({"interaction": 1}, "interaction must be a bool"),
        ({"config": ["a"]}, "config must be a dict"),
        ({"config": {"x": torch.zeros(2)}}, r"config\.x holds a Tensor"),
        ({"config": {3: "a"}}, "key 3 that is not a string"),
        ({"state_dict": [1, 2]}, "state_dict must be a dict"),
        ({"state_dict": {"mean": 1.0}}, r"state_dict\['mean'\] is a float"),
        ({"format": True}, "has format True"),
        ({"format": 99}, "has format 99"),
    ],
)
def test_load_checks_field_types(tmp_path, fields, message):
    """Every field is type-checked before the module is built, naming the file (format 3:
    no checksum in the way)."""
    f = tmp_path / "fields.pt"
    torch.save(_blob(_model(), fmt=3, **fields), f)
    with pytest.raises(ValueError, match=_names(f) + ".*" + message):
        LearnedRisk.load(f, allow_unchecked=True)


def test_load_checks_tensor_names_shapes_and_std(tmp_path):
    m = _model()
    cases = {
        "shape": ({"heads.w2": torch.zeros(6, 16, 15)}, r"'heads\.w2' has shape \(6, 16, 15\)"),
        "missing": ({"heads.w2": None}, r"missing tensors \['heads\.w2'\]"),
        "extra": ({"joint.0.weight": torch.zeros(16, 6)}, r"unexpected tensors \['joint\.0\.weight'\]"),
        "integer": ({"mean": torch.zeros(6, dtype=torch.long)}, "not a dense floating-point tensor"),
        "std": ({"std": torch.zeros(6)}, "'std'.*must be > 0"),
    }
    for what, (change, message) in cases.items():
        state = {k: v.clone() for k, v in m.state_dict().items()}
        for k, v in change.items():
            if v is None:
                del state[k]
            else:
                state[k] = v
        f = tmp_path / f"{what}.pt"
        torch.save(_blob(m, state_dict=state), f)
        with pytest.raises(ValueError, match=_names(f) + ".*" + message):
            LearnedRisk.load(f)


@pytest.mark.parametrize("interaction", [False, True])
def test_round_trip(tmp_path, interaction):
    """A good model comes back with identical tensors and outputs; its file is format 4, a
    weights-only torch.load reads it, and the config was stored as plain data."""
    m = _model(interaction=interaction)
    m.config = {"scene_hash": "abc", "n": np.int64(3), "rate": np.float32(0.5), "shape": (2, 3),
                "where": Path("runs/x"), "nested": {"on": np.bool_(True), 1: None}}
    f = tmp_path / "model.pt"
    m.save(f)
    blob = torch.load(f, weights_only=True)
    assert blob["format"] == MODEL_FORMAT == 4 and isinstance(blob["checksum"], str)
    m2 = LearnedRisk.load(f, expect={"scene_hash": "abc", "n": 3})
    assert (m2.feature_names, m2.hidden, m2.interaction) == (m.feature_names, m.hidden, m.interaction)
    assert m2.config == {"scene_hash": "abc", "n": 3, "rate": 0.5, "shape": [2, 3], "where": "runs/x",
                         "nested": {"on": True, "1": None}}
    ref = m.state_dict()
    assert ref.keys() == m2.state_dict().keys()
    assert all(torch.equal(ref[k], v) for k, v in m2.state_dict().items())
    x = _features()
    np.testing.assert_array_equal(m.risk(x), m2.risk(x))
    np.testing.assert_array_equal(m.curve("turn")(x[:, 3]), m2.curve("turn")(x[:, 3]))
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]  # no temp file left


@pytest.mark.parametrize(
    "tamper",
    [
        lambda b: b["state_dict"]["heads.b3"].add_(1e-3),  # a changed (still finite) value
        lambda b: b["state_dict"]["std"].mul_(2.0),
        lambda b: b.__setitem__("config", {"scene_hash": "xyz"}),  # to pass another expect
        lambda b: b.__setitem__("feature_names", list(reversed(b["feature_names"]))),
    ],
    ids=["weight", "std", "config", "feature_order"],
)
def test_checksum_catches_tampering(tmp_path, tamper):
    """A blob changed and written back with torch.save keeps its old checksum: refused."""
    f = tmp_path / "model.pt"
    _model().save(f)
    blob = torch.load(f, weights_only=True)
    tamper(blob)
    torch.save(blob, f)
    with pytest.raises(ValueError, match=_names(f) + ".*checksum"):
        LearnedRisk.load(f)


def test_reads_format_3_files(tmp_path):
    """Files of the previous save (format 3: the module's OrderedDict state_dict, no
    checksum) still load on request (``allow_unchecked=True``, with a warning), weights-only,
    with the interaction head."""
    m = _model(interaction=True)
    f = tmp_path / "old.pt"
    torch.save({"format": 3, "feature_names": list(FEATURE_NAMES), "hidden": 16, "interaction": True,
                "state_dict": m.state_dict(), "config": {"scene_hash": "abc"}}, f)
    with pytest.warns(UserWarning, match="format 3, which has no checksum"):
        m2 = LearnedRisk.load(f, expect={"scene_hash": "abc"}, allow_unchecked=True)
    assert m2.interaction
    x = _features()
    np.testing.assert_array_equal(m.risk(x), m2.risk(x))
