"""Hardening of the job scripts (fit_risk.py, train_rl.py, evaluate.py): bad job configs,
RL settings, broken checkpoints, unwritable --out folders, clashing overrides and worker
processes that outlive a killed job all end in one named error line (or are survived)."""

import json
import multiprocessing
import os
import runpy
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from training import config as C
from training.fit_risk import FitConfig

ROOT = Path(__file__).resolve().parent.parent
SCENE = str(ROOT / "configs" / "staircase.yaml")


def _script_error(monkeypatch, script: str, *args: str) -> str:
    """Run ``training/<script>`` as ``__main__`` in-process; the one-line message it exits with."""
    monkeypatch.setattr(sys, "argv", [script, *args])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(ROOT / "training" / script), run_name="__main__")
    msg = exc.value.code
    assert isinstance(msg, str) and msg.startswith("error: "), msg
    assert "\n" not in msg and "Traceback" not in msg, msg
    return msg


# -- 7: malformed job config files --------------------------------------------------------------
@pytest.mark.parametrize("content, why", [
    (b"a: [1,", "line 1, column 7"),  # yaml.parser.ParserError
    (b"model:\n  lr: 0.1\n   hidden: 3\n", "line 3"),  # yaml.scanner.ScannerError
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "not UTF-8"),  # UnicodeDecodeError
    (b"a: 1\x00\x01\x02", "not valid YAML"),  # valid UTF-8, but control characters: yaml ReaderError
])
def test_malformed_job_config_is_a_config_error_naming_the_file(tmp_path, monkeypatch, content, why):
    f = tmp_path / "job.yaml"
    f.write_bytes(content)
    for load in (lambda: C.load(FitConfig, f), lambda: C.load_section(FitConfig, f, "fit")):
        with pytest.raises(C.ConfigError, match=why) as exc:
            load()
        assert str(f) in str(exc.value) and "\n" not in str(exc.value)
    msg = _script_error(monkeypatch, "train_rl.py", "--config", str(f))
    assert str(f) in msg and why in msg


# -- 9: RL settings -----------------------------------------------------------------------------
@pytest.mark.parametrize("over, key", [
    ({"checkpoint_every": -1}, "checkpoint_every"),
    ({"gamma": 2}, "gamma"),
    ({"gamma": 0}, "gamma"),
    ({"learning_rate": -1}, "learning_rate"),
    ({"learning_rate": 0}, "learning_rate"),
    ({"seed": -1}, "seed"),
    ({"n_steps": 1, "n_envs": 1}, "n_steps"),  # PPO's rollout of one step: NaN advantages in SB3
    ({"name": ""}, "name"),
])
def test_rl_settings_are_checked_where_they_enter(over, key):
    from training import train_rl

    with pytest.raises(C.ConfigError, match=key):
        C.load(train_rl.RLConfig, None, over)
    items = [f"{k}={json.dumps(v)}" for k, v in over.items()]
    with pytest.raises(C.ConfigError, match=key):
        train_rl.parse(["--config", str(ROOT / "configs" / "quick.yaml"), *items])


# -- 10: resume past a truncated checkpoint -----------------------------------------------------
def test_resume_falls_back_past_a_truncated_checkpoint(tmp_path, capsys, caplog):
    """A checkpoint cut short by a crash mid-save is named and skipped; the run resumes from
    the newest one that loads; with none loading, the error lists them."""
    from training import train_rl

    cfg = C.load(train_rl.RLConfig, None, {"total_timesteps": 64, "n_envs": 1, "n_steps": 32, "batch_size": 16,
                                           "checkpoint_every": 32, "max_episode_steps": 6})
    train_rl.main(cfg, out=tmp_path)
    ckpts = tmp_path / "checkpoints"
    assert sorted(f.name for f in ckpts.iterdir()) == ["ppo_32_steps.zip", "ppo_64_steps.zip"]
    newest, older = ckpts / "ppo_64_steps.zip", ckpts / "ppo_32_steps.zip"
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # the crash: half a zip
    capsys.readouterr()

    longer = C.load(train_rl.RLConfig, None, {**C.to_dict(cfg), "total_timesteps": 96})
    with caplog.at_level("WARNING", logger="risk_aware"):
        train_rl.main(longer, out=tmp_path, resume=True)
    err = capsys.readouterr().err
    said = [r.getMessage() for r in caplog.records if r.name == "risk_aware"]
    assert any("warning" in m and newest.name in m for m in said) and "Traceback" not in err
    info = json.loads((tmp_path / "train.json").read_text())
    assert info["resumed_from_steps"] == 32 and info["env_steps"] == 96

    for f in ckpts.iterdir():  # now every one is broken
        f.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(C.ConfigError, match="no checkpoint") as exc:
        train_rl.main(longer, out=tmp_path, resume=True)
    for name in ("ppo_96_steps.zip", "ppo_64_steps.zip", older.name):
        assert name in str(exc.value)


# -- 11: --out that cannot be written -----------------------------------------------------------
def _bad_out(tmp_path: Path, case: str) -> Path:
    if case == "file":
        (tmp_path / "taken").write_text("x")
        return tmp_path / "taken"
    if case == "under_file":
        (tmp_path / "taken").write_text("x")
        return tmp_path / "taken" / "out"
    if os.geteuid() == 0:  # root ignores permission bits; nothing can create files in /proc/self
        return Path("/proc/self")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return ro / "out"


@pytest.mark.parametrize("case", ["file", "under_file", "read_only"])
@pytest.mark.parametrize("script", ["fit_risk.py", "train_rl.py", "evaluate.py"])
def test_unwritable_out_is_one_error_line(tmp_path, monkeypatch, script, case):
    out = _bad_out(tmp_path, case)
    try:
        msg = _script_error(monkeypatch, script, "--out", str(out))
    finally:
        if case == "read_only" and os.geteuid() != 0:
            (tmp_path / "ro").chmod(0o755)
    assert msg.startswith(f"error: cannot write --out {out}: "), msg


# -- 15: clashing overrides ---------------------------------------------------------------------
@pytest.mark.parametrize("items", [["a=1", "a.b=2"], ["a.b=2", "a=1"], ["collect.x.y=1", "collect.x=2"]])
def test_clashing_overrides_name_both(items):
    with pytest.raises(C.ConfigError) as exc:
        C.parse_overrides(items)
    assert all(repr(i) in str(exc.value) for i in items)
    assert C.parse_overrides(["a=1", "a=2"]) == {"a": 2}  # the same key twice: the last wins
    assert C.parse_overrides(["a.b=1", "a.c=2"]) == {"a": {"b": 1, "c": 2}}


def test_clashing_overrides_through_the_scripts():
    from training import fit_risk

    with pytest.raises(C.ConfigError, match="collect.eval_trials=3"):
        fit_risk.parse(["collect=1", "collect.eval_trials=3"])
    with pytest.raises(C.ConfigError, match="--workers"):
        fit_risk.parse(["--workers", "2", "collect=1"])


# -- worker processes die with their parent -----------------------------------------------------
def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


_EVAL_PARENT = """
import sys, threading, time
sys.path.insert(0, "tests")  # spawned workers inherit it: they import worker_helpers.nap
from worker_helpers import nap
from training import evaluate
from training.executor import Executor
d, scene = sys.argv[1], sys.argv[2]
ex = Executor(evaluate._init_agent, (scene, f"{d}/model.zip", 5), workers=2)
list(ex.run(nap, [0.5, 0.5]))  # both workers have loaded the agent
threading.Thread(target=lambda: list(ex.run(nap, [120])), daemon=True).start()  # one busy, one idle
time.sleep(1)
print(" ".join(map(str, ex._pool._processes)), flush=True)
time.sleep(120)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_evaluate_workers_die_with_a_killed_parent(tmp_path):
    """SIGKILL an evaluation holding a pool of RL episode workers (one busy, one idle): both exit."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401

    env = gym.make("TetheredStair-v0", config=SCENE, max_episode_steps=5)  # an untrained agent will do
    PPO("MlpPolicy", env, n_steps=8, batch_size=4, device="cpu").save(tmp_path / "model.zip")
    (tmp_path / "train.json").write_text(json.dumps({"algo": "ppo"}))
    parent = subprocess.Popen([sys.executable, "-c", _EVAL_PARENT, str(tmp_path), SCENE], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    workers: list[int] = []
    try:
        line = parent.stdout.readline()
        workers = [int(p) for p in line.split()]
        assert len(workers) == 2 and all(map(_alive, workers)), line
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in workers if _alive(p)], "workers outlived their parent"
    finally:
        for pid in [parent.pid, *workers]:
            if pid == parent.pid and parent.poll() is not None:
                continue
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        parent.wait(10)


def _env_factory_probe(q, scene: str, goals: list) -> None:
    """In a spawned child, as in a SubprocVecEnv worker: build the training env and report the
    threads, which include die_with_parent's watchdog."""
    from training import train_rl

    train_rl.make_env(scene, goals, 5, 0, 0)()
    q.put(sorted(t.name for t in threading.enumerate()))


def test_rl_env_factory_ties_subprocess_workers_to_their_parent():
    from training import train_rl

    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_env_factory_probe, args=(q, SCENE, [(8, 8, 10)]))
    proc.start()
    try:
        names = q.get(timeout=60)
    finally:
        proc.join(30)
    assert "die-with-parent" in names
    # In the training process itself (DummyVecEnv), the factory must not tie it to its parent.
    train_rl.make_env(SCENE, [(8, 8, 10)], 5, 0, 0)()
    assert "die-with-parent" not in {t.name for t in threading.enumerate()}


def test_quiet_keeps_only_warnings_and_errors(tmp_path):
    """--quiet: no progress bar and no 'wrote' message; the result still goes to stdout."""
    from training.log import quiet_requested

    assert quiet_requested(["--quiet", "x=1"]) and quiet_requested(["-q"])
    assert not quiet_requested(["x=1"]) and not quiet_requested(["--", "-q"])
    out = tmp_path / "t"
    args = ["--out", str(out), "train_paths=1", "eval_paths=0", "train_trials=2", "max_states=3"]
    loud = subprocess.run([sys.executable, "training/collect_trials.py", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert loud.returncode == 0 and "trials" in loud.stderr  # the tqdm bar
    quiet = subprocess.run([sys.executable, "training/collect_trials.py", "--quiet", "--resume", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
    assert quiet.returncode == 0 and str(out) in quiet.stdout
    assert "trials:" not in quiet.stderr and "it/s" not in quiet.stderr and "trial/s" not in quiet.stderr
