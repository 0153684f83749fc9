"""Every ``python ...`` command quoted in the README, docs/ and studies/ names a script that
exists and options that script accepts (checked against its ``--help``, without running it)."""

import re
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "studies" / "README.md"]
COMMAND = re.compile(r"python3? ((?:-m [\w.]+)|(?:[\w./-]+\.py))((?:[ \t]+[^\s`|]+)*)")


def quoted_commands() -> list[tuple[str, str, list[str]]]:
    """(document, script or module, options) of every command in code spans and blocks."""
    out = []
    for doc in DOCS:
        text = doc.read_text()
        spans = re.findall(r"`([^`\n]+)`", text) + [ln for ln in text.splitlines() if ln.startswith("    ")]
        for span in spans:
            for m in COMMAND.finditer(span.split("#")[0]):
                opts = [t.split("=")[0] for t in m.group(2).split() if t.startswith("--")]
                out.append((doc.name, m.group(1), opts))
    return out


@cache
def help_text(target: str) -> str:
    args = [sys.executable, *target.split()] if target.startswith("-m ") else [sys.executable, str(ROOT / target)]
    r = subprocess.run([*args, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"{target} --help failed: {r.stderr[-500:]}"
    return r.stdout


CASES = quoted_commands()


def test_the_docs_quote_commands():
    assert len(CASES) > 30 and any(t == "training/fit_risk.py" for _, t, _ in CASES)


@pytest.mark.parametrize("doc,target,opts", CASES, ids=[f"{d}:{t}:{' '.join(o)}" for d, t, o in CASES])
def test_quoted_command_exists_and_takes_its_options(doc, target, opts):
    if not target.startswith("-m "):
        assert (ROOT / target).is_file(), f"{doc} quotes {target}, which does not exist"
    if target == "-m pytest" or target.startswith("-m risk.paper"):
        return  # not our parser (pytest), or no options
    text = help_text(target)
    for o in opts:
        assert re.search(rf"(^|[\s\[,]){re.escape(o)}\b", text), f"{doc}: {target} has no option {o}"
