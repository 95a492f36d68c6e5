"""The sweep's error: a sweep cannot start or its results folder is damaged."""
from __future__ import annotations


class SweepError(ValueError):
    """A sweep cannot start (e.g. its results folder belongs to another study)."""
