"""How much of each method's t_rel is the length of its steps, and how much their direction
(``hybrid-vo eval lengths``), from the pose files of ``hybrid-vo eval synthetic`` /
``hybrid-vo compare`` runs: ``RUN/<world>/<method>/*.txt`` and ``RUN/<world>/gt/*.txt``, or one
compare folder ``RUN/<method>/*.txt``.

Per method and world: the KITTI t_rel (%) / r_rel (deg/100 m) and t_rel again after each of
three repairs from the ground truth (``true lengths``: every step at its true length, direction
and rotation kept; ``one scale``: all steps times one factor per world; ``true rotations``: every
step with its true rotation, translation kept), the length ratio (estimated over true path
length), the pitch drift (deg per 100 moving pairs) and r_rel without it. The maths is
:func:`hybrid_vo.eval.kitti_metric.length_heading_split`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.eval.kitti_metric import length_heading_split
from hybrid_vo.io.poses import read_kitti_poses

SPLIT_KEYS = ("t_rel", "r_rel", "length_ratio", "t_rel_true_lengths", "t_rel_one_scale", "t_rel_true_rotations",
              "pitch_drift", "r_rel_no_pitch_drift")
HEADER = ("| method | world | t_rel | r_rel | length ratio | t_rel, true lengths | t_rel, one scale | "
          "t_rel, true rotations | pitch drift | r_rel, no pitch drift |\n|---|---|---|---|---|---|---|---|---|---|")


def _pose_file(d: Path) -> Path | None:
    """The first KITTI pose file (*.txt) of folder ``d``, None when it has none."""
    files = sorted(d.glob("*.txt"))
    return files[0] if files else None


def worlds_of(run: Path) -> dict[str, Path]:
    """{world name: folder with gt/ and the method folders} of a report or compare run
    (InputError naming ``run`` when it holds none)."""
    run = Path(run)
    if (run / "gt").is_dir():
        return {run.name: run}
    worlds = {d.name: d for d in sorted(run.iterdir()) if (d / "gt").is_dir()} if run.is_dir() else {}
    if not worlds:
        raise InputError("no world folder with gt/ poses", run)
    return worlds


def _mean(rows: dict[str, dict]) -> dict:
    """Each key's mean over the worlds (None where any world's is None)."""
    return {k: (float(np.mean([r[k] for r in rows.values()])) if all(r[k] is not None for r in rows.values())
                else None) for k in SPLIT_KEYS}


def length_heading_report(run: Path, methods: list[str]) -> dict:
    """{method: {"worlds": {world: length_heading_split's dict}, "mean": {key: mean or None}}}
    for the ``methods`` (in order) that have pose files in the run folder ``run``."""
    worlds = worlds_of(run)
    out: dict = {}
    for m in methods:
        rows = {}
        for w, d in worlds.items():
            pf, gf = _pose_file(d / m), _pose_file(d / "gt")
            if pf is not None and gf is not None:
                rows[w] = length_heading_split(read_kitti_poses(gf), read_kitti_poses(pf))
        if rows:
            out[m] = {"worlds": rows, "mean": _mean(rows)}
    return out


def _row(method: str, world: str, r: dict) -> str:
    cells = ["-" if r[k] is None else f"{r[k]:.3f}" if k == "length_ratio" else f"{r[k]:.2f}" for k in SPLIT_KEYS]
    return f"| {method} | {world} | " + " | ".join(cells) + " |"


def format_lengths(report: dict) -> str:
    """:func:`length_heading_report` as a Markdown table: a row per method and world, then the
    method's mean row."""
    lines = [HEADER]
    for m, d in report.items():
        lines += [_row(m, w, r) for w, r in d["worlds"].items()] + [_row(m, "mean", d["mean"])]
    return "\n".join(lines)
