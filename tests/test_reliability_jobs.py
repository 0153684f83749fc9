"""Issue 26 (hardening), rows 1, 2, 5, 9, 10, 11, 14 and 17: the jobs' output folders are
locked before anything is written in them, config files are read by one strict YAML loader
(no aliases, no duplicate keys, errors with file, line and column, short echoed values),
a full disk is one error line that leaves nothing looking finished, and sizes and seeds are
bounded where the config enters."""

import errno
import fcntl
import os
import re
import shutil
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from test_reliability_scripts import _script_error as script_error  # noqa: E402  (tests/ is on sys.path)

from training import config as C
from training.collect_trials import CollectConfig, collect
from training.collect_trials import main as collect_main
from training.fit_risk import FitConfig
from training.fit_risk import main as fit_main
from training.fit_risk import parse as fit_parse

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(train_paths=2, train_trials=2, eval_paths=1, eval_trials=4, max_states=4, shard_trials=2)
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _fit_cfg(trials: Path, **model) -> FitConfig:
    return C.load(FitConfig, None, {"name": "t", "collect": {**TINY, "out": str(trials), "workers": 1},
                                    "model": {"max_epochs": 2, "patience": 1, **model}})


def _rl_cfg():
    from training import train_rl

    return C.load(train_rl.RLConfig, None, {"total_timesteps": 64, "n_envs": 1, "n_steps": 32, "batch_size": 16,
                                            "checkpoint_every": 0, "max_episode_steps": 6})


def _snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (relative path -> bytes)."""
    return {str(f.relative_to(d)): f.read_bytes() for f in sorted(d.rglob("*")) if f.is_file()}


def _one_short_line(msg: str, limit: int = 400) -> None:
    assert "\n" not in msg and "Traceback" not in msg, msg[:500]
    assert len(msg) < limit, f"{len(msg)} characters: {msg[:300]}..."


@contextmanager
def _held(*lock_files: Path):
    """Another process holding ``flock`` on each of ``lock_files`` (it writes its pid in them)."""
    code = ("import fcntl, os, sys, time\n"
            "fds = [os.open(p, os.O_RDWR | os.O_CREAT) for p in sys.argv[1:]]\n"
            "for fd in fds:\n"
            "    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB); os.ftruncate(fd, 0)\n"
            "    os.write(fd, str(os.getpid()).encode())  # truncated first: a copied lock may hold a longer pid\n"
            "print('locked', flush=True); time.sleep(120)\n")
    for f in lock_files:
        f.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", code, *map(str, lock_files)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield proc
    finally:
        proc.kill()
        proc.wait()


def _script_error(monkeypatch, script: str, *args: str) -> str:
    """Run ``training/<script>`` as ``__main__`` in-process; the short one-line message it exits with."""
    msg = script_error(monkeypatch, script, *args)
    _one_short_line(msg)
    return msg


@pytest.fixture(scope="module")
def fit_run(tmp_path_factory) -> Path:
    """A finished tiny fit whose --out is also its collect.out (one folder, both locks)."""
    out = tmp_path_factory.mktemp("fit") / "run"
    assert fit_main(_fit_cfg(out), out=out, progress=False) == out
    return out


def _copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# -- row 1: nothing written before the locks are held ------------------------------------------
@pytest.mark.parametrize("held", ["trials", "both"])
def test_row1_a_refused_fit_leaves_every_file_as_it_was(fit_run, tmp_path, held):
    """Issue 26 row 1: a fit refused by a lock (the trial folder's, or the out folder's and the
    trial folder's, as a running fit holds them) has not written its config.yaml: the folder of a
    finished run still describes the model it holds, byte for byte."""
    out = _copy_run(fit_run, tmp_path / "run")  # a finished run: config.yaml, model.pt, metrics.json
    trials = tmp_path / "trials"
    locks = [trials / ".collect.lock"] + ([out / ".job.lock"] if held == "both" else [])
    with _held(*locks) as proc:
        before, trials_before = _snapshot(out), _snapshot(trials)
        what = "a job" if held == "both" else "a collection"
        with pytest.raises(ValueError, match=rf"^{what} is already running in .* \(pid {proc.pid}\b") as exc:
            fit_main(_fit_cfg(trials, hidden=8), out=out, progress=False)
        _one_short_line(str(exc.value))
        assert _snapshot(out) == before
        assert _snapshot(trials) == trials_before


# -- row 2: every job locks its --out ----------------------------------------------------------
@pytest.mark.parametrize("job", ["fit_risk", "train_rl", "evaluate", "collect_trials"])
def test_row2_a_second_job_on_the_same_out_is_refused_naming_the_first(tmp_path, job):
    """Issue 26 row 2: two jobs with the same --out (fit_risk with another collect.out, train_rl,
    evaluate, collect_trials): the second fails at once naming the first's pid, and writes nothing."""
    from training import evaluate, train_rl

    out = tmp_path / "out"
    out.mkdir()
    (out / "config.yaml").write_text("name: first\n")
    lock = out / (".collect.lock" if job == "collect_trials" else ".job.lock")
    run = {
        "fit_risk": lambda: fit_main(_fit_cfg(tmp_path / "other_trials"), out=out, progress=False),
        "train_rl": lambda: train_rl.main(_rl_cfg(), out=out, progress=False),
        "evaluate": lambda: evaluate.main(C.load(evaluate.EvalConfig, None, {"trials": 1, "methods": ["shortest"]}),
                                          out=out, progress=False),
        "collect_trials": lambda: collect_main(["--out", str(out), "--workers", "1", "-q",
                                                *(f"{k}={v}" for k, v in TINY.items())]),
    }[job]
    with _held(lock) as proc:
        before = _snapshot(out)
        t = time.time()
        with pytest.raises(ValueError, match=rf"already running in {re.escape(str(out))} \(pid {proc.pid}\b") as exc:
            run()
        assert time.time() - t < 30
        _one_short_line(str(exc.value))
        assert _snapshot(out) == before
    assert not (tmp_path / "other_trials").exists()  # the refused fit made no trial folder either


def test_row2_a_fit_whose_out_is_its_trial_folder_holds_both_locks_once(fit_run):
    """Issue 26 row 2: --out and collect.out the same folder: the fit takes the job lock and the
    collection lock (two files), finishes, and releases both."""
    assert (fit_run / "metrics.json").is_file() and (fit_run / "plan.json").is_file()
    for name in (".job.lock", ".collect.lock"):
        assert int((fit_run / name).read_text()) == os.getpid()
        with open(fit_run / name) as fh:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released on return


# -- row 5: alias bombs and huge echoed values -------------------------------------------------
def _bomb(levels: int = 7) -> str:
    parts = ["&a [x,x,x,x,x,x,x,x,x]"]
    for i in range(1, levels):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        parts.append(f"&{cur} [{','.join([f'*{prev}'] * 9)}]")
    return "[" + ", ".join(parts) + "]"


@pytest.mark.parametrize("where", ["name", "causes"])
def test_row5_a_yaml_alias_bomb_is_refused_in_one_short_line(tmp_path, where):
    """Issue 26 row 5: a ~300-byte "billion laughs" file (7 levels of aliases) in ``name`` or
    ``causes.*``: refused at once, one short line naming the file, line and column."""
    f = tmp_path / "bomb.yaml"
    f.write_text(f"name: {_bomb()}\n" if where == "name" else f"causes:\n  oscillation: {_bomb()}\n")
    assert len(f.read_bytes()) < 400
    t = time.time()
    with pytest.raises(C.ConfigError) as exc:
        C.load_section(FitConfig, f, "fit")
    assert time.time() - t < 5
    msg = str(exc.value)
    _one_short_line(msg, 300)
    assert str(f) in msg and re.search(r"line \d+, column \d+", msg) and "alias" in msg


def test_row5_echoed_values_are_cut_short(tmp_path):
    """Issue 26 row 5: an error that echoes a value (training config, simulator config's type
    and range checks) cuts it to a short repr, naming the key."""
    big = "[" + ", ".join(["1"] * 20000) + "]"
    f = tmp_path / "job.yaml"
    f.write_text(f"name: {big}\n")
    with pytest.raises(C.ConfigError, match=r"^name must be a string, got \[1, 1,") as exc:
        C.load(FitConfig, f)
    _one_short_line(str(exc.value), 200)
    import envs

    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(f"scene: {{goal: {big}}}\n")  # a range check (_check) echoing the value
    with pytest.raises(C.ConfigError, match=r"scene\.goal must be a viewpoint name") as exc:
        envs.load_config(ROOT / "configs" / "staircase.yaml", overlay=overlay)
    _one_short_line(str(exc.value))
    with pytest.raises(C.ConfigError, match=r"override .* must look like key=value") as exc:
        C.parse_overrides(["x" * 100000])
    _one_short_line(str(exc.value), 200)


# -- row 9: one strict reader for every config file --------------------------------------------
@pytest.mark.parametrize("text, why", [
    ("collect:\n  seed: [1,\n", r"is not valid YAML: line \d+, column \d+"),
    ("collect: !!python/object/apply:os.system [echo hi]\n", r"is not valid YAML: line 1, column 10: .*python/object"),
    ("collect: [1, 2]\n", r"section 'collect' must be a mapping, got \[1, 2\]"),
])
def test_row9_collect_config_errors_are_one_line_naming_the_file(tmp_path, monkeypatch, text, why):
    """Issue 26 row 9: collect_trials.py --config with a syntax error, a python tag or a
    ``collect:`` that is not a mapping: a ConfigError naming the file (line and column for
    YAML errors), printed as one ``error:`` line; no folder made."""
    f = tmp_path / "f.yaml"
    f.write_text(text)
    out = tmp_path / "trials"
    with pytest.raises(C.ConfigError, match=why) as exc:
        collect_main(["--config", str(f), "--out", str(out)])
    assert str(f) in str(exc.value)
    _one_short_line(str(exc.value))
    msg = _script_error(monkeypatch, "collect_trials.py", "--config", str(f), "--out", str(out))
    assert re.search(why, msg) and str(f) in msg
    assert not out.exists()


def test_row9_every_yaml_file_goes_through_the_strict_loader(tmp_path):
    """Issue 26 row 9: no module outside tests calls yaml.safe_load / yaml.load itself; risk
    curves files and key=value overrides use the same strict loader."""
    calls = subprocess.run(["grep", "-rnE", r"yaml\.(safe_)?load\(", "risk", "envs", "planners", "training",
                            "benchmarks", "studies", "--include=*.py"], cwd=ROOT, capture_output=True, text=True)
    assert calls.stdout == "", calls.stdout
    import risk

    f = tmp_path / "curves.yaml"
    f.write_text("turn: &t {r_max: 0.2}\ndistance: *t\n")
    with pytest.raises(ValueError, match=rf"risk curve file {re.escape(str(f))} is not valid YAML: line 1, column 7"):
        risk.load_curves(f)
    with pytest.raises(C.ConfigError, match=r"override 'x=&a 1': value is not valid YAML \(line 1, column 1"):
        C.parse_overrides(["x=&a 1"])
    assert C.parse_overrides(["a.b=[1, 2.5, x]", "c=null"]) == {"a": {"b": [1, 2.5, "x"]}, "c": None}


# -- row 10: a full disk -----------------------------------------------------------------------
def _full_on(monkeypatch, target: str, name: str) -> None:
    """Make the write of the file called ``name`` fail half-way with ENOSPC."""
    if target == "text":
        real = Path.write_text

        def write_text(self, data, *a, **k):
            if self.name.startswith(f".{name}"):
                real(self, data[: len(data) // 2], *a, **k)
                raise ENOSPC
            return real(self, data, *a, **k)

        monkeypatch.setattr(Path, "write_text", write_text)
    else:
        from matplotlib.figure import Figure

        real_fig = Figure.savefig

        def savefig(self, fname, *a, **k):
            if Path(fname).name.startswith(f".{Path(name).stem}"):
                Path(fname).write_bytes(b"\x89PNG half")
                raise ENOSPC
            return real_fig(self, fname, *a, **k)

        monkeypatch.setattr(Figure, "savefig", savefig)


@pytest.mark.parametrize("target, name", [("text", "metrics.json"), ("text", "history.json"), ("png", "loss.png")])
def test_row10_full_disk_in_a_fit_is_one_line_and_leaves_it_visibly_unfinished(fit_run, tmp_path, monkeypatch,
                                                                                target, name):
    """Issue 26 row 10: a write the disk refuses in a fit (re-run over a finished folder): one
    line naming the file and "no space left"; no temporary file is left, and the folder has no
    metrics.json (the earlier run's is gone: nothing half-written looks finished)."""
    out = _copy_run(fit_run, tmp_path / "run")
    _full_on(monkeypatch, target, name)
    with pytest.raises(ValueError) as exc:
        fit_main(_fit_cfg(out), out=out, progress=False)
    msg = str(exc.value)
    _one_short_line(msg)
    assert msg == f"cannot write {out / name}: No space left on device"
    assert not (out / "metrics.json").exists()
    assert not [f.name for f in out.iterdir() if ".tmp" in f.name]


def test_row10_full_disk_while_collecting_is_one_error_line(tmp_path, monkeypatch):
    """Issue 26 row 10: a shard the disk refuses: ``error: cannot write .../shard_N.npz: No space
    left on device`` on one line, no temporary file, no shard."""
    real = np.savez

    def savez(fh, **arrays):
        fh.write(b"PK half a shard")
        raise ENOSPC

    monkeypatch.setattr(np, "savez", savez)
    out = tmp_path / "trials"
    msg = _script_error(monkeypatch, "collect_trials.py", "--out", str(out), "--workers", "1", "-q",
                        *(f"{k}={v}" for k, v in TINY.items()))
    assert re.fullmatch(rf"error: cannot write {re.escape(str(out))}/shard_\d{{5}}\.npz: No space left on device", msg)
    assert sorted(f.name for f in out.iterdir()) == [".collect.lock", "plan.json"]
    monkeypatch.setattr(np, "savez", real)
    from training import atomic

    with pytest.raises(atomic.OutDirError, match=r"^cannot write .*progress\.csv: No space left on device$"):
        with atomic.write_errors(out):  # what SB3's own writers raise inside a job
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "progress.csv"))


# -- row 11: sizes bounded at config time ------------------------------------------------------
@pytest.mark.parametrize("script, item, key", [
    ("fit_risk", "model.hidden=1000000", "model.hidden"),
    ("fit_risk", "model.lr=1.0e+300", "model.lr"),
    ("fit_risk", "model.max_epochs=1000000000", "model.max_epochs"),
    ("fit_risk", "model.batch_size=1000000000000", "model.batch_size"),
    ("fit_risk", "collect.train_trials=1000000000", "collect.train_trials"),
    ("fit_risk", "collect.eval_trials=1000000", "collect.train_paths * collect.train_trials"),  # 30 paths x 1e6
    ("train_rl", "n_steps=1000000000", "n_steps"),
    ("train_rl", "total_timesteps=1000000000000", "total_timesteps"),
    ("train_rl", "n_envs=100000", "n_envs"),
    ("train_rl", "learning_rate=1.0e+300", "learning_rate"),
    ("evaluate", "trials=1000000000000", "trials"),
])
def test_row11_sizes_and_rates_are_bounded_where_the_config_enters(tmp_path, script, item, key):
    """Issue 26 row 11: a width, rate, epoch count, batch, trial count or step count that would
    blow up memory or time is a ConfigError at parse time naming the key and its bound."""
    import importlib

    mod = importlib.import_module(f"training.{script}")
    with pytest.raises(C.ConfigError) as exc:
        mod.parse(["--out", str(tmp_path / "out"), item])
    msg = str(exc.value)
    assert msg.startswith(key) and "at most" in msg, msg
    _one_short_line(msg)
    assert not (tmp_path / "out").exists()


# -- row 14: seeds -------------------------------------------------------------------------------
@pytest.mark.parametrize("script, item, key", [
    ("fit_risk", "seed=1180591620717411303424", "seed"),  # 2**70
    ("fit_risk", "collect.seed=-1", "collect.seed"),
    ("evaluate", "seed=-1", "seed"),
])
def test_row14_seeds_out_of_range_are_config_errors_naming_the_range(tmp_path, script, item, key):
    """Issue 26 row 14: a seed outside 0..2**32-1 is refused at parse time with the key and
    the allowed range."""
    import importlib

    mod = importlib.import_module(f"training.{script}")
    with pytest.raises(C.ConfigError, match=rf"^{re.escape(key)} must be in \[0, 2\*\*32 - 1\] = \[0, 4294967295\]"):
        mod.parse(["--out", str(tmp_path / "out"), item])


def test_row14_a_refused_collection_leaves_no_folder_behind(tmp_path, monkeypatch):
    """Issue 26 row 14: ``collect_trials.py seed=-1`` is refused before any folder is made; and a
    collection failing after it made its (nested) folder removes the folders it made."""
    out = tmp_path / "a" / "b" / "trials"
    with pytest.raises(C.ConfigError, match=r"^collect\.seed must be in \[0, 2\*\*32 - 1\]"):
        collect_main(["--out", str(out), "seed=-1", *(f"{k}={v}" for k, v in TINY.items())])
    assert list(tmp_path.iterdir()) == []

    import training.collect_trials as ct

    def boom(cfg):
        raise ValueError("planning failed")

    monkeypatch.setattr(ct, "plan_paths", boom)
    with pytest.raises(ValueError, match="planning failed"):
        collect(C.load(CollectConfig, None, {**TINY, "out": str(out), "workers": 1}), progress=False)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "keep").write_text("x")
    with pytest.raises(ValueError, match="planning failed"):
        collect(C.load(CollectConfig, None, {**TINY, "out": str(out), "workers": 1}), progress=False)
    assert _snapshot(tmp_path) == {"a/keep": b"x"}  # only what this run made is gone


# -- row 17: duplicate keys ----------------------------------------------------------------------
def test_row17_duplicate_keys_are_refused_naming_the_key_and_both_lines(tmp_path):
    """Issue 26 row 17: ``name:`` twice (or a repeated key anywhere: a nested job key, a scene
    file, an override value) is a ConfigError naming the key and both lines, not last-wins."""
    f = tmp_path / "job.yaml"
    f.write_text("name: first\nseed: 1\nname: second\n")
    with pytest.raises(C.ConfigError) as exc:
        C.load_section(FitConfig, f, "fit")
    msg = str(exc.value)
    assert msg == (f"config file {f} is not valid YAML: line 3, column 1: "
                   "duplicate key 'name' (first at line 1, column 1)")
    f.write_text("fit:\n  model:\n    hidden: 8\n    lr: 0.1\n    hidden: 32\n")
    with pytest.raises(C.ConfigError, match=r"line 5, column 5: duplicate key 'hidden' \(first at line 3, column 5\)"):
        fit_parse(["--config", str(f)])
    import envs

    scene = tmp_path / "scene.yaml"
    scene.write_text((ROOT / "configs" / "staircase.yaml").read_text() + "\nname: again\n")
    with pytest.raises(C.ConfigError, match=r"line \d+, column 1: duplicate key 'name' \(first at line \d+"):
        envs.load_config(scene)
    with pytest.raises(C.ConfigError, match=r"duplicate key 'a'"):
        C.parse_overrides(["causes={a: [turn], a: [distance]}"])
