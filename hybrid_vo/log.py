"""User-facing messages: the package logs to the ``hybrid_vo`` logger (one logger per module,
``logging.getLogger(__name__)``) and never prints.

The command line calls :func:`enable_stderr`, which shows INFO and
above on stderr as plain lines, as the one-line notes of the CLI contract (docs/conventions.md);
a program that imports the package sees nothing unless it configures logging itself.
"""
from __future__ import annotations

import logging
import sys

ROOT = "hybrid_vo"
logging.getLogger(ROOT).addHandler(logging.NullHandler())


class _StderrHandler(logging.Handler):
    """Writes each record to the *current* ``sys.stderr`` (so captured streams see it)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(self.format(record), file=sys.stderr, flush=True)
        except Exception:  # noqa: BLE001 - logging must never raise
            self.handleError(record)


def enable_stderr(level: int = logging.INFO) -> None:
    """Show the package's messages of ``level`` and above on stderr (idempotent)."""
    log = logging.getLogger(ROOT)
    if not any(isinstance(h, _StderrHandler) for h in log.handlers):
        h = _StderrHandler()
        h.setFormatter(logging.Formatter("%(message)s"))
        log.addHandler(h)
    log.setLevel(level)
