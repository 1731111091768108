#!/usr/bin/env python
"""How much of each method's t_rel is the length of its steps, and how much their direction.

Reads the pose files of ``hybrid-vo eval synthetic`` / ``hybrid-vo compare`` runs (``RUN/<world>/
<method>/*.txt`` and ``RUN/<world>/gt/*.txt``, or one compare folder ``RUN/<method>/*.txt``) and
prints, per method and world, the KITTI t_rel (%) / r_rel (deg/100 m) and t_rel again after
each of three repairs from the ground truth:

* ``true lengths``: every step keeps its rotation and direction, its length is the true one;
* ``one scale``: all steps times one factor per world (true path length / estimated);
* ``true rotations``: every step keeps its translation, its rotation is the true one.

``length ratio`` is the estimated path length over the true one. t_rel that ``true lengths``
removes is step length; what ``true rotations`` removes is heading drift. ``pitch drift`` is
the mean pitch error (deg) per 100 moving pairs, and ``r_rel, no pitch drift`` the r_rel with
that one constant per world taken off every moving pair.

    python tools/diag_length.py runs/eval_synthetic --methods fused,pnp,lvo,road

The maths is :func:`hybrid_vo.eval.kitti_metric.length_heading_split`.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _pose_file(d: Path) -> Path | None:
    files = sorted(d.glob("*.txt"))
    return files[0] if files else None


def worlds_of(run: Path) -> dict[str, Path]:
    """{world name: folder with gt/ and the method folders} of a report or compare run."""
    if (run / "gt").is_dir():
        return {run.name: run}
    return {d.name: d for d in sorted(run.iterdir()) if (d / "gt").is_dir()}


def main(argv=None) -> int:
    from hybrid_vo.io.poses import read_kitti_poses
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.kitti_metric import length_heading_split

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="a hybrid-vo eval synthetic --out or hybrid-vo compare --out folder")
    ap.add_argument("--methods", default="fused,pnp,lvo,road,baseline")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    a = ap.parse_args(argv)
    worlds = worlds_of(a.run) if a.run.is_dir() else {}
    if not worlds:
        print(f"diag_length: {a.run}: no world folder with gt/ poses", file=sys.stderr)
        return 2
    f = lambda v: "-" if v is None else f"{v:.2f}"
    keys = ("t_rel", "r_rel", "length_ratio", "t_rel_true_lengths", "t_rel_one_scale", "t_rel_true_rotations",
            "pitch_drift", "r_rel_no_pitch_drift")
    row = lambda m, w, r: f"| {m} | {w} | " + " | ".join(
        f"{r[k]:.3f}" if k == "length_ratio" and r[k] is not None else f(r[k]) for k in keys) + " |"
    print("| method | world | t_rel | r_rel | length ratio | t_rel, true lengths | t_rel, one scale | "
          "t_rel, true rotations | pitch drift | r_rel, no pitch drift |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    out: dict = {}
    try:
        for m in [s.strip() for s in a.methods.split(",") if s.strip()]:
            rows = {}
            for w, d in worlds.items():
                pf, gf = _pose_file(d / m), _pose_file(d / "gt")
                if pf is None or gf is None:
                    continue
                rows[w] = length_heading_split(read_kitti_poses(gf), read_kitti_poses(pf))
                print(row(m, w, rows[w]))
            if rows:
                mean = {k: (float(np.mean([r[k] for r in rows.values()]))
                            if all(r[k] is not None for r in rows.values()) else None) for k in keys}
                print(row(m, "mean", mean))
                out[m] = {"worlds": rows, "mean": mean}
    except InputError as exc:
        print(f"diag_length: error: {exc}", file=sys.stderr)
        return 2
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = a.json.with_name(f".{a.json.name}.tmp")
        tmp.write_text(json.dumps(out, indent=1))
        tmp.replace(a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
