"""The study package's exceptions."""

from __future__ import annotations


class StudyError(ValueError):
    """A study file or its setting is invalid; the message names the file and the key,
    or the scheduler address that could not be reached."""
