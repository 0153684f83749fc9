"""Install outside the checkout: the wheel, installed into a fresh venv, works from another
directory (the scene and curve configs ship as package data read with importlib.resources)."""

import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(".venv", ".git", "runs", "build", "*.egg-info", "__pycache__", ".pytest_cache")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv holding only the built wheel; its dependencies come from this environment's
    site-packages through a path file (no editable finder: that file's .pth files are not run)."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=SKIP)
    wheels = tmp / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                        str(wheels), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = wheels.glob("risk_aware-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--target", str(site),
                        "-q", str(wheel)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    (site / "zz_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    return py, site, elsewhere


def _run(py, cwd, code: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(py), "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_gym_make_from_another_directory_uses_the_packaged_scene(installed):
    py, site, elsewhere = installed
    r = _run(py, elsewhere, "import envs, envs.config as c, gymnasium as gym\n"
                            "obs, info = gym.make('TetheredStair-v0').reset(seed=0)\n"
                            "print(envs.__file__); print(c.DEFAULT_CONFIG_PATH); print(obs.shape)")
    assert r.returncode == 0, r.stderr[-2000:]
    pkg, cfg, shape = r.stdout.split()
    assert pkg.startswith(str(site)) and cfg.startswith(str(site)) and cfg.endswith("staircase.yaml")
    assert shape == "(29,)"
    r = _run(py, elsewhere, "import gymnasium as gym\nprint(gym.make('envs:TetheredStair-v0').reset(seed=1)[0].shape)")
    assert r.returncode == 0 and "(29,)" in r.stdout, r.stderr[-2000:]


def test_paper_tables_from_the_installed_package(installed):
    py, _, elsewhere = installed
    r = subprocess.run([str(py), "-m", "risk.paper"], cwd=elsewhere, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "0.714" in r.stdout and "0.575" in r.stdout


def test_every_shipped_config_is_in_the_wheel(installed):
    _, site, _ = installed
    shipped = sorted(p.name for p in (site / "risk_aware_configs").glob("*.yaml"))
    assert shipped == sorted(p.name for p in (ROOT / "configs").glob("*.yaml"))
