"""Errors raised by the planners."""

from __future__ import annotations

__all__ = ["NoPathError", "LabelLimitError"]


class NoPathError(Exception):
    """The goal cannot be reached from the start through viable cells."""


class LabelLimitError(RuntimeError):
    """The exact (label-setting) search created more labels than its ``max_labels`` cap."""
