#!/usr/bin/env python
"""Flow evaluation with this checkout's defaults: ``hybrid-vo eval flow`` (the work:
hybrid_vo/eval/flow_eval.py) on ../shared/data/kitti (or $HYBRID_VO_SHARED_DATA/kitti),
synthetic worlds cached in runs/synth_cache, output in runs/eval_flow, unless given.

    .venv/bin/python tools/eval_flow.py [--weights W.pt] [--out DIR] [...]

Every option of ``hybrid-vo eval flow --help`` is accepted.
"""
from __future__ import annotations

import sys

from eval_depth import REPO, SHARED, with_defaults  # tools/ is on sys.path when run as a script


def main(argv: list[str] | None = None) -> None:
    from hybrid_vo.cli import main as cli

    argv = sys.argv[1:] if argv is None else argv
    cli(["eval", "flow", *with_defaults(argv, {"--root": SHARED / "kitti", "--synth-cache": REPO / "runs" / "synth_cache",
                                               "--out": REPO / "runs" / "eval_flow"})])


if __name__ == "__main__":
    main()
