"""Reliability of trial collection (hardening issue, rows 3, 4, 5, 6, 8 and 11 for
collect_trials.py): shards checked against their plan, one collector per folder, workers
that die with the collector, a scene checked before anything is written, and one-line
errors for an unwritable --out."""

import fcntl
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from training import config as C
from training.collect_trials import CollectConfig, collect
from training.collect_trials import main as collect_main
from training.shards import ShardError, Trials, load_trials, read_shard, write_shard

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(train_paths=2, train_trials=2, eval_paths=1, eval_trials=4, max_states=4, shard_trials=2)
N_TRIALS, N_SHARDS = 8, 4


def _tiny(out, **kw):
    return C.load(CollectConfig, None, {**TINY, "out": str(out), "workers": 1, **kw})


@pytest.fixture(scope="module")
def trials_dir(tmp_path_factory):
    """One finished tiny collection (4 shards of 2 trials), copied by the tests that change it."""
    return collect(_tiny(tmp_path_factory.mktemp("collection") / "trials"), progress=False)


def _copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "trials"
    shutil.copytree(src, dst)
    return dst


# -- processes ------------------------------------------------------------------------------------
def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of a process, None if it is gone."""
    try:
        txt = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = txt[txt.rindex(")") + 2 :].split()
    return fields[0], int(fields[1])


def _alive(pid: int) -> bool:
    s = _stat(pid)
    return s is not None and s[0] not in "ZX"  # a zombie is dead, it only waits to be reaped


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            s = _stat(int(d.name))
            if s is not None and s[1] == pid and s[0] not in "ZX":
                kids.append(int(d.name))
    return kids


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _wait_gone(pids, timeout: float) -> list[int]:
    deadline = time.time() + timeout
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def _kill(pids) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# -- row 3: a shard replaced by a copy of another -------------------------------------------------
def test_row3_shard_replaced_by_a_copy_of_another_is_refused(trials_dir, tmp_path):
    d = _copy(trials_dir, tmp_path)
    shutil.copy(d / "shard_00000.npz", d / "shard_00001.npz")  # 2 duplicates, 2 missing trials
    with pytest.raises(ShardError, match=r"shard_00001\.npz is misplaced.*shard 0.*duplicate of shard_00000"):
        collect(_tiny(d), resume=True, progress=False)
    with pytest.raises(ShardError, match=r"shard_00001\.npz is misplaced"):
        load_trials(d)


def test_row3_swapped_or_rewritten_shards_are_refused(trials_dir, tmp_path):
    d = _copy(trials_dir, tmp_path)
    a, b = d / "shard_00001.npz", d / "shard_00002.npz"
    a.rename(d / "x.npz")
    b.rename(a)
    (d / "x.npz").rename(b)  # each file holds the other's trials: index in meta != file name
    with pytest.raises(ShardError, match=r"shard_00001\.npz is misplaced: its metadata says it is shard 2"):
        load_trials(d)
    with pytest.raises(ShardError, match=r"shard_00001\.npz is misplaced"):
        collect(_tiny(d), resume=True, progress=False)
    # shard 0's trials under shard 1's name with shard 1's metadata: the content is checked too
    d = _copy(trials_dir, tmp_path / "2")
    t0, _ = read_shard(d / "shard_00000.npz")
    _, m1 = read_shard(d / "shard_00001.npz")
    write_shard(d / "shard_00001.npz", t0, m1)
    with pytest.raises(ShardError, match=r"shard_00001\.npz holds other trials than the planned jobs 2\.\.3"):
        load_trials(d)


# -- row 4: an extra copy of a shard under another index -----------------------------------------
@pytest.mark.parametrize("name", ["shard_00004.npz", "shard_00000 (copy).npz"])
def test_row4_extra_copy_of_a_shard_is_refused(trials_dir, tmp_path, name):
    d = _copy(trials_dir, tmp_path)
    assert len(load_trials(d)[0]) == N_TRIALS  # the intact folder loads, each trial once
    shutil.copy(d / "shard_00000.npz", d / name)
    with pytest.raises(ShardError, match=rf"{name.replace('(', '.').replace(')', '.')} is not planned"):
        load_trials(d)
    with pytest.raises(ShardError, match="is not planned"):
        collect(_tiny(d), resume=True, progress=False)


def test_row4_job_ids_are_never_counted_twice_even_without_a_plan(tmp_path):
    n = 2
    t = Trials(job=np.arange(n), path_id=np.zeros(n, int), seed=np.arange(n), fail=np.full(n, -1),
               reason=np.array(["", ""]), length=np.full(n, 2), cells=np.zeros((2 * n, 3), int),
               features=np.ones((2 * n, 6)))
    write_shard(tmp_path / "shard_00000.npz", t, {"collect_hash": "h"})
    write_shard(tmp_path / "shard_00007.npz", t, {"collect_hash": "h"})
    with pytest.raises(ShardError, match=r"shard_00007\.npz repeats job ids \[0, 1\] of .*shard_00000\.npz"):
        load_trials(tmp_path)


# -- row 5: SIGKILL of the collector's main process only ------------------------------------------
def test_row5_workers_die_with_a_killed_collector(tmp_path):
    out = tmp_path / "run"
    code = (
        "from training.collect_trials import main; "
        f"main(['--out', r'{out}', '--workers', '2', 'train_paths=0', 'eval_paths=1', 'eval_trials=400', "
        "'max_states=4', 'shard_trials=1'])"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            workers = [p for p in _children(proc.pid) if "resource_tracker" not in _cmdline(p)]
            if len(workers) == 2 and len(list(out.glob("shard_*.npz"))) >= 2:
                break  # both workers are up and flying
            time.sleep(0.1)
        assert proc.poll() is None and len(workers) == 2, "the collector did not start its 2 workers"
        workers = _children(proc.pid)  # the workers and multiprocessing's resource tracker
        os.kill(proc.pid, signal.SIGKILL)  # the main process only
        proc.wait()
        left = _wait_gone(workers, timeout=6)
        assert not left, f"processes {[(p, _cmdline(p)[:80]) for p in left]} outlived their SIGKILLed collector"
    finally:
        proc.kill()
        _kill(workers)


def test_die_with_parent_exits_when_the_parent_is_killed():
    for ignore_term in (False, True):  # True: PR_SET_PDEATHSIG's SIGTERM is ignored; the watchdog acts
        child = (
            "import signal, time; from training.workers import die_with_parent; die_with_parent(period=0.2); "
            + ("signal.signal(signal.SIGTERM, signal.SIG_IGN); " if ignore_term else "")
            + "print('ready', flush=True); time.sleep(120)"
        )
        parent = (
            "import subprocess, sys, time; "
            f"c = subprocess.Popen([sys.executable, '-c', {child!r}]); print(c.pid, flush=True); time.sleep(120)"
        )
        proc = subprocess.Popen([sys.executable, "-c", parent], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        pid = None
        try:
            pid = int(proc.stdout.readline())
            assert proc.stdout.readline().strip() == "ready"
            assert _alive(pid)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            assert not _wait_gone([pid], timeout=5), f"ignore_term={ignore_term}: the child outlived its parent"
        finally:
            proc.kill()
            if pid is not None:
                _kill([pid])
    # a parent that is already gone: exit at once
    r = subprocess.run([sys.executable, "-c", f"from training.workers import die_with_parent; "
                        f"die_with_parent(parent={_dead_pid()}); print('survived')"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "survived" not in r.stdout


# -- row 6: two collectors on one folder ----------------------------------------------------------
def test_row6_second_collector_on_a_folder_fails_naming_the_first(trials_dir, tmp_path):
    d = _copy(trials_dir, tmp_path)  # complete: a collector that got the lock would return at once
    holder = (
        "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); "
        "fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB); os.write(fd, str(os.getpid()).encode()); "
        "print('locked', flush=True); time.sleep(120)"
    )
    proc = subprocess.Popen([sys.executable, "-c", holder, str(d / ".collect.lock")], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        before = {f.name: f.stat().st_mtime_ns for f in d.iterdir()}
        t = time.time()
        with pytest.raises(ValueError, match=rf"a collection is already running in .*trials \(pid {proc.pid}"):
            collect(_tiny(d), resume=True, progress=False)
        assert time.time() - t < 10
        assert {f.name: f.stat().st_mtime_ns for f in d.iterdir()} == before  # nothing touched
    finally:
        proc.kill()
        proc.wait()
    collect(_tiny(d), resume=True, progress=False)  # the lock died with its holder
    # the lock file names its last holder, and collect released it on return
    assert int((d / ".collect.lock").read_text()) == os.getpid()
    with open(d / ".collect.lock") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released after collect returned


def test_row6_temp_files_are_removed_only_when_their_writer_is_dead(trials_dir, tmp_path):
    d = _copy(trials_dir, tmp_path)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        mine = d / f".shard_00001.npz.{live.pid}.tmp"  # another collector's worker, still writing
        stale = d / f".shard_00002.npz.{_dead_pid()}.tmp"  # a killed worker's leftover
        mine.write_bytes(b"partial")
        stale.write_bytes(b"partial")
        collect(_tiny(d), resume=True, progress=False)
        assert mine.is_file(), "a live writer's temporary file was deleted"
        assert not stale.exists(), "a dead writer's temporary file was kept"
    finally:
        live.kill()
        live.wait()


# -- row 8: a missing or broken scene file ---------------------------------------------------------
def test_row8_scene_is_checked_before_anything_is_written(tmp_path):
    out = tmp_path / "trials"
    with pytest.raises(C.ConfigError, match=r"collect\.scene: scene file .*nope\.yaml does not exist"):
        collect_main(["--out", str(out), "scene=nope.yaml"])
    assert not out.exists()
    with pytest.raises(C.ConfigError, match=r"collect\.scene: .*nope\.yaml"):
        collect(CollectConfig(scene="nope.yaml", out=str(out)), progress=False)  # built without validate
    assert not out.exists()
    bad = tmp_path / "bad.yaml"
    bad.write_text("nonsense: 1\n")
    with pytest.raises(C.ConfigError, match=r"collect\.scene: .*bad\.yaml.*nonsense"):
        C.load(CollectConfig, None, {"scene": str(bad), "out": str(out)})
    with pytest.raises(C.ConfigError, match=r"collect\.scene: .* is not a file"):
        C.load(CollectConfig, None, {"scene": str(tmp_path), "out": str(out)})
    from training.fit_risk import parse  # fit_risk validates at parse, before it writes config.yaml

    with pytest.raises(C.ConfigError, match=r"collect\.scene: scene file .*nope\.yaml"):
        parse(["collect.scene=nope.yaml", f"collect.out={out}"])
    assert not out.exists()


# -- row 11: an unwritable --out -------------------------------------------------------------------
def _tiny_args(out) -> list[str]:
    return ["--out", str(out), *(f"{k}={v}" for k, v in TINY.items())]


@pytest.mark.parametrize("case", ["file", "under_file", "read_only"])
def test_row11_unwritable_out_is_one_error_line(tmp_path, case):
    f = tmp_path / "f"
    f.write_text("x")
    out = {"file": f, "under_file": f / "sub", "read_only": tmp_path / "ro" / "trials"}[case]
    if case == "read_only":
        (tmp_path / "ro").mkdir()
        (tmp_path / "ro").chmod(0o500)
        if os.access(tmp_path / "ro", os.W_OK):
            (tmp_path / "ro").chmod(0o700)
            pytest.skip("running as root: a read-only folder is still writable")
    try:
        with pytest.raises(ValueError, match=rf"^cannot write --out {out}: "):
            collect_main(_tiny_args(out))
    finally:
        if case == "read_only":
            (tmp_path / "ro").chmod(0o700)


def test_row11_cli_prints_one_line_for_an_existing_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    r = subprocess.run([sys.executable, "training/collect_trials.py", *_tiny_args(f)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("pybullet build time")]  # C import banner
    assert lines == [f"error: cannot write --out {f}: it exists and is not a folder"]
    assert r.stdout == ""


def test_a_missing_physics_overlay_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(C.ConfigError, match="collect.physics: overlay file .*nope.yaml does not exist"):
        CollectConfig(out=str(tmp_path / "t"), physics="nope.yaml").validate()
    assert not (tmp_path / "t").exists()
