#!/usr/bin/env python
"""Render a synthetic training/test set with this checkout's defaults: ``hybrid-vo synth
--split`` (the work: hybrid_vo/synth/dataset.py), split train unless given, following the
KITTI trajectories of $HYBRID_VO_KITTI/poses, else ../shared/data/kitti/poses when present.

    python tools/make_synth_dataset.py --out data/synth --split train --seeds 0,1,2
    python tools/make_synth_dataset.py --out data/synth --split test --seeds 0 --frames 600

Same as ``hybrid-vo synth --split train --seeds 0,1,2 --out data/synth [--poses DIR]``; every
option of ``hybrid-vo synth --help`` is accepted.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

SHARED_POSES = Path(os.environ.get("HYBRID_VO_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) \
    / "kitti" / "poses"


def main(argv: list[str] | None = None) -> None:
    from hybrid_vo.cli import main as cli
    from hybrid_vo.synth.dataset import default_pose_dir

    argv = list(sys.argv[1:] if argv is None else argv)
    given = {a.split("=", 1)[0] for a in argv}
    if "--split" not in given and "--seq" not in given:
        argv += ["--split", "train"]
    if not given & {"--poses", "--generated", "--seq"} and default_pose_dir() is None and SHARED_POSES.is_dir():
        argv += ["--poses", str(SHARED_POSES)]
    cli(["synth", *argv])


if __name__ == "__main__":
    main()
