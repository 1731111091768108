#!/usr/bin/env python
"""Depth evaluation with this checkout's defaults: ``hybrid-vo eval depth`` (the work:
hybrid_vo/eval/depth_eval.py) on ../shared/data/kitti (or $HYBRID_VO_SHARED_DATA/kitti),
synthetic worlds cached in runs/synth_cache, output in runs/eval_depth, unless given.

    .venv/bin/python tools/eval_depth.py [--weights W.pt] [--out DIR] [--no-sgbm] [...]

Every option of ``hybrid-vo eval depth --help`` is accepted.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("HYBRID_VO_SHARED_DATA", REPO.parent / "shared" / "data"))


def with_defaults(argv: list[str], defaults: dict[str, Path]) -> list[str]:
    """argv plus ``--option value`` for each default option not given (and, for --root, present)."""
    given = {a.split("=", 1)[0] for a in argv}
    extra = []
    for opt, value in defaults.items():
        if opt not in given and (opt != "--root" or (value / "sequences").is_dir()):
            extra += [opt, str(value)]
    return [*argv, *extra]


def main(argv: list[str] | None = None) -> None:
    from hybrid_vo.cli import main as cli

    argv = sys.argv[1:] if argv is None else argv
    cli(["eval", "depth", *with_defaults(argv, {"--root": SHARED / "kitti", "--synth-cache": REPO / "runs" / "synth_cache",
                                                "--out": REPO / "runs" / "eval_depth"})])


if __name__ == "__main__":
    main()
