"""The trial pool (training.executor): every chunk's result exactly once, per-trial progress,
workers that die and are replaced, the Ray backend bit-identical to processes, versions
checked, unreachable clusters refused quickly."""

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from training import config as C
from training.collect_trials import CollectConfig, collect
from training.executor import Executor, ExecutorError, WorkerVersionError, check_address
from training.shards import read_shard

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))  # spawned workers inherit sys.path: worker_helpers
from worker_helpers import nap, square_or_die  # noqa: E402

HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason='ray is not installed (pip install -e ".[ray]")')
TINY = dict(train_paths=2, train_trials=2, eval_paths=1, eval_trials=4, max_states=4, shard_trials=2)


class Bar:
    """A progress sink that records every update."""

    def __init__(self):
        self.n, self.updates = 0, []

    def update(self, k):
        self.n += k
        self.updates.append(k)


def _tasks(tmp_path, n=6):
    marker = tmp_path / "die-once"
    marker.write_text("")
    return [(x, str(marker)) for x in range(n)], marker


# -- process backend ------------------------------------------------------------------------------
def test_every_chunk_once_in_any_order():
    with Executor(workers=2) as ex:
        got = list(ex.run(nap, [0.2, 0.0, 0.1, 0.0]))
    assert sorted(i for i, _ in got) == [0, 1, 2, 3]
    assert dict(got) == {0: 0.2, 1: 0.0, 2: 0.1, 3: 0.0}


def test_a_dead_worker_costs_only_a_rerun(tmp_path):
    tasks, marker = _tasks(tmp_path)
    with Executor(workers=2) as ex:
        got = list(ex.run(square_or_die, tasks))
    assert not marker.exists()  # a worker did die
    assert sorted(i for i, _ in got) == list(range(6))  # nothing lost, nothing twice
    assert dict(got) == {x: x * x for x in range(6)}


def test_workers_that_keep_dying_give_up(tmp_path):
    tasks, marker = _tasks(tmp_path, 4)
    with Executor(workers=1, retries=0) as ex, pytest.raises(ExecutorError, match="died 1 times"):
        list(ex.run(square_or_die, tasks))


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ExecutorError, match="unknown backend"):
        Executor(backend="threads")
    with pytest.raises(ExecutorError, match="needs backend 'ray'"):
        Executor(address="auto")
    with pytest.raises(ExecutorError, match="HOST:PORT"):
        check_address("no-port-here")
    cfg = C.load(CollectConfig, None, {**TINY, "backend": "ray", "address": "10.0.0.1:6379"})
    assert cfg.backend == "ray"
    with pytest.raises(C.ConfigError, match="collect.backend"):
        C.load(CollectConfig, None, {**TINY, "backend": "mpi"})
    with pytest.raises(C.ConfigError, match="collect.address"):
        C.load(CollectConfig, None, {**TINY, "address": "auto"})


def test_collection_progress_moves_per_trial(tmp_path):
    bar = Bar()
    cfg = C.load(CollectConfig, None, {**TINY, "out": str(tmp_path / "t"), "workers": 2})
    from training import collect_trials

    with collect_trials.executor(cfg.scene, 2) as ex:
        tasks = [([(0, 0, 0, 1), (1, 0, 1, 2)], {0: [[2, 8, 18], [3, 8, 18]]})] * 3
        list(ex.run(collect_trials._fly_shard, tasks, progress=bar))
    assert bar.n == 6 and set(bar.updates) <= {1, 2}  # trial by trial, not a shard at a time


def _kill_one_worker_mid_collection(out: Path, backend: str) -> subprocess.CompletedProcess:
    code = (
        "from training.collect_trials import main; "
        f"main(['--out', r'{out}', '--workers', '2', '--backend', '{backend}', 'train_paths=0', 'eval_paths=2', "
        "'eval_trials=12', 'max_states=6', 'shard_trials=6'])"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    killed = None
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and killed is None:
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            worker = ("multiprocessing" in cmd and "spawn_main" in cmd and ppid == proc.pid) if backend == "process" \
                else ("_RayWorker" in cmd or "ray::_RayWorker" in cmd)
            if worker and (out / "plan.json").exists():
                time.sleep(1.0)  # inside its first shard (6 trials take several seconds)
                os.kill(int(d.name), signal.SIGKILL)
                killed = int(d.name)
                break
        time.sleep(0.05)
    out_, err = proc.communicate(timeout=300)
    assert killed is not None, "found no worker to kill"
    return subprocess.CompletedProcess(proc.args, proc.returncode, out_, err)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
# the ray case is slow (18 s; the default suite stays under 10 min on 2 cores): ray's own
# actor replacement is in the default suite below
@pytest.mark.parametrize("backend", ["process", pytest.param("ray", marks=[needs_ray, pytest.mark.slow])])
def test_collection_survives_a_killed_worker(tmp_path, backend):
    """SIGKILL one of two workers inside a shard: the collection finishes, every shard once."""
    res = _kill_one_worker_mid_collection(tmp_path / "t", backend)
    assert res.returncode == 0, res.stderr[-2000:]
    shards = sorted((tmp_path / "t").glob("shard_*.npz"))
    assert len(shards) == 4
    jobs = np.concatenate([read_shard(f)[0].job for f in shards])
    assert sorted(jobs.tolist()) == list(range(24))


# -- ray backend ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_ray():
    if not HAS_RAY:
        pytest.skip('ray is not installed (pip install -e ".[ray]")')
    import ray

    from training.executor import ray_runtime_env

    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False,
             runtime_env=ray_runtime_env())
    yield ray
    ray.shutdown()


@needs_ray
def test_ray_runs_every_chunk_once_and_replaces_a_dead_actor(local_ray, tmp_path):
    tasks, marker = _tasks(tmp_path)
    bar = Bar()
    with Executor(backend="ray", workers=2) as ex:
        got = list(ex.run(square_or_die, tasks, progress=bar))
    assert not marker.exists()
    assert sorted(i for i, _ in got) == list(range(6))
    assert dict(got) == {x: x * x for x in range(6)}


@needs_ray
def test_ray_refuses_a_worker_of_another_code_version(local_ray, monkeypatch):
    import training.shards

    monkeypatch.setattr(training.shards, "code_version", lambda: "driver-only")
    with Executor(backend="ray", workers=1) as ex, pytest.raises(WorkerVersionError, match="same checkout"):
        list(ex.run(nap, [0.0]))


@needs_ray
def test_ray_shards_are_bit_identical_to_process_shards(local_ray, tmp_path):
    a = collect(C.load(CollectConfig, None, {**TINY, "out": str(tmp_path / "p"), "workers": 2}), progress=False)
    b = collect(C.load(CollectConfig, None, {**TINY, "out": str(tmp_path / "r"), "workers": 2, "backend": "ray"}),
                progress=False)
    fa, fb = sorted(a.glob("shard_*.npz")), sorted(b.glob("shard_*.npz"))
    assert [f.name for f in fa] == [f.name for f in fb] and len(fa) == 4
    for x, y in zip(fa, fb):
        (ta, ma), (tb, mb) = read_shard(x), read_shard(y)
        assert ma == mb
        for k in vars(ta):
            assert np.array_equal(getattr(ta, k), getattr(tb, k)), (x.name, k)


@needs_ray
def test_an_unreachable_cluster_fails_fast_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    for address in ("127.0.0.1:1", "10.255.255.1:6379"):  # refused; silently dropped
        t = time.monotonic()
        r = subprocess.run([sys.executable, "training/collect_trials.py", "--out", str(out), "--backend", "ray",
                            "--address", address, "train_paths=1", "eval_paths=0"],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert time.monotonic() - t < 30
        # refused at the TCP check, or (where something answers on the port) by Ray's handshake
        assert r.returncode != 0 and f"the Ray cluster at {address}" in r.stderr, r.stderr[-500:]
        assert "Traceback" not in r.stderr
        assert not out.exists()


# -- the throughput benchmark measures what collection flies ------------------------------------
@pytest.mark.slow  # 22 s of flights; a benchmark's own check, kept out of the default suite
def test_bench_env_flies_the_main_jobs_first_jobs_and_times_the_engine():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_env

    from training.collect_trials import CollectConfig as CC
    from training.collect_trials import plan_paths
    from training.shards import trial_seed

    scene, jobs = bench_env.collect_jobs(3)
    assert scene.endswith("configs/staircase.yaml") and len(jobs) == 3
    import yaml

    cfg = CC(**yaml.safe_load((ROOT / "configs/fit_risk.yaml").read_text())["collect"])
    first = plan_paths(cfg)[0]
    assert [c for c, _ in jobs] == [first["cells"]] * 3  # the plan's first path, its first 3 trials
    assert [s for _, s in jobs] == [trial_seed(cfg.seed, 0, k) for k in range(3)]
    rate, share, sim_time = bench_env.collect_speed(2)
    assert rate > 0 and 0.05 < share < 0.95  # the engine is a real, partial share of a trial
    assert sim_time > 0.5  # at least the hold at s_0, simulated seconds per trial
