"""The README's commands are the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    lines = ROOT.joinpath("README.md").read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip().startswith("python3 -m venv")]


def test_readme_has_exactly_two_commands():
    cmds = _commands()
    assert len(cmds) == 2, cmds
    assert cmds[0].endswith("python training/fit_risk.py") and cmds[1].endswith("python -m pytest")


def test_ci_runs_the_readme_test_command_word_for_word():
    ci = ROOT.joinpath(".ci", "run").read_text().splitlines()
    assert _commands()[1] in [ln.strip() for ln in ci]
    assert "set -euo pipefail" in ci


def _snippets(text: str) -> list[str]:
    import re

    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_snippets_run_from_another_directory(tmp_path):
    """The README's "Use it" snippets run as written, from a directory that is not the checkout."""
    import subprocess
    import sys

    snippets = _snippets(ROOT.joinpath("README.md").read_text())
    assert len(snippets) >= 2
    for code in snippets:
        r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"snippet failed:\n{code}\n{r.stderr[-2000:]}"
