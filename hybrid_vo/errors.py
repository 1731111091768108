"""The one exception type for bad user input.

Every loader, parser and command raises :class:`InputError` for input it cannot use
(missing frames, malformed calibration or pose lines, wrong image sizes, NaN depth, a
checkpoint of another model, ...). The CLI turns it into one line on stderr and exit 2.
"""
from __future__ import annotations

from os import PathLike


class InputError(ValueError):
    """Bad input: names the file (when there is one) and what is wrong with it."""

    def __init__(self, problem: str, path: str | PathLike | None = None):
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)
