"""Messages of the jobs: ``logging`` on stderr, and the ``--quiet`` flag every job takes.

A job's result (the JSON summary of ``fit_risk.py``, the output folder) goes to stdout with
``print``; everything said along the way (what was written, warnings) goes through the
``risk_aware`` logger, and progress bars are tqdm's. ``--quiet`` keeps warnings and errors and
drops the rest, bars included.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable

__all__ = ["LOGGER", "add_quiet", "setup", "quiet_requested", "run_cli"]

LOGGER = logging.getLogger("risk_aware")


def add_quiet(ap: argparse.ArgumentParser) -> None:
    """Add ``--quiet`` / ``-q`` to a job's parser."""
    ap.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only: no progress bars or messages")


def quiet_requested(argv: list[str] | None = None) -> bool:
    """Whether ``--quiet`` / ``-q`` is among the arguments (``sys.argv[1:]`` by default), read
    before the job's own parser runs so that its errors are already logged the right way."""
    args = sys.argv[1:] if argv is None else argv
    if "--" in args:
        args = args[: args.index("--")]
    return any(a in ("-q", "--quiet") for a in args)


def setup(quiet: bool) -> None:
    """Configure the ``risk_aware`` logger for a job run from the command line."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    LOGGER.handlers[:] = [handler]
    LOGGER.setLevel(logging.WARNING if quiet else logging.INFO)
    LOGGER.propagate = False


def run_cli(main: Callable[[], object], errors: tuple[type[BaseException], ...] = (ValueError,)) -> None:
    """Run a script's ``main()``; one of ``errors`` (bad input, named by the script) is printed
    as ``error: ...`` on stderr and exits with status 2, without a traceback."""
    try:
        main()
    except errors as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
