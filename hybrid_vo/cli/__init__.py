"""Command line: ``hybrid-vo <command>``.

Each command lives in its own module of this package and registers itself on
:data:`hybrid_vo.cli.app.app`; modules import only typer at the top and their heavy
dependencies inside the command function, so ``hybrid-vo --help`` stays instant.
Bad input (:class:`hybrid_vo.errors.InputError`) becomes one line on stderr and exit 2.
"""
from __future__ import annotations

import importlib
import pkgutil
import sys

from hybrid_vo.cli.app import app, train_app
from hybrid_vo.errors import InputError

_NOT_COMMANDS = {"app", "common"}

for _mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if not _mod.name.startswith("_") and _mod.name not in _NOT_COMMANDS:
        importlib.import_module(f"{__name__}.{_mod.name}")


def main(argv: list[str] | None = None) -> None:
    """Console entry point: the package's messages go to stderr (hybrid_vo.log)."""
    from hybrid_vo.log import enable_stderr

    enable_stderr()
    try:
        app(args=argv, prog_name="hybrid-vo")
    except InputError as exc:
        print(f"hybrid-vo: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("hybrid-vo: interrupted", file=sys.stderr)
        sys.exit(130)


__all__ = ["app", "train_app", "main"]
