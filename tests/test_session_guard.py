"""tests/conftest.py: a run whose tests leave a process or a thread behind still exits."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

LEAKY = '''
import subprocess, threading, time
def test_leaves_a_process_and_a_thread():
    subprocess.Popen(["sleep", "600"])
    threading.Thread(target=time.sleep, args=(600,)).start()
'''


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_leaky_run_exits_with_its_status_and_names_what_it_left(tmp_path):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_leaky.py").write_text(LEAKY)
    env = {**os.environ, "RISK_TESTS_EXIT_GRACE_S": "2"}
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert time.monotonic() - t0 < 60, "the guard did not end the run"
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "1 passed" in r.stdout
    assert "killing process" in r.stderr and "sleep 600" in r.stderr
    assert "did not exit 2 s after the session" in r.stderr and "_shutdown" in r.stderr
    # the process it named is gone
    pid = int(r.stderr.split("killing process ", 1)[1].split()[0])
    assert not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1][:3]
