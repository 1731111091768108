"""The synthetic benchmark (``hybrid-vo eval synthetic``): every method on a set of synthetic
worlds, Table-I style.

For each world (by default the paper's test sequences 03-07 and 10: their generated drives, or
with ``trajectories`` worlds laid along the real KITTI trajectories of the same ids) it runs
``compare``'s methods and tabulates t_rel (%) and r_rel (deg/100 m) of the KITTI devkit, each
stream's NEES (mean / median over its accepted pairs), the mean row and whether the fused stream
is at or below the best single stream on each world. Worlds are rendered once and cached; each
world's compare outputs go to OUT/NN/, the table to OUT/report.md and OUT/report.json.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.factory import open_tuning_world
from hybrid_vo.eval.compare import camera_note, run_compare
from hybrid_vo.io.atomic import write_json_atomic, write_text_atomic
from hybrid_vo.streams import ALL_STREAMS, Stream

log = logging.getLogger(__name__)
TEST_SPLIT = ("03", "04", "05", "06", "07", "10")
NEES_STREAMS = (Stream.PNP.value, Stream.LVO.value)


def run_synthetic_benchmark(seqs, frames: int, methods: list[str], out: str | Path, config: str | None = None,
                            seed: int = 0, baseline_cam: str = "road", trajectories: str | Path | None = None,
                            preset: str = "default") -> dict:
    """Run ``methods`` on the worlds ``seqs`` (``frames`` frames each, world seed ``seed``) and
    write the report; returns {"sequences": {seq: compare summary}, "mean", "mean_nees",
    "median_nees", "goals", "report_md"}."""
    out = Path(out)
    rows = {}
    for s in seqs:
        seq = open_tuning_world(s, frames, seed=seed, trajectories=trajectories)
        summ = run_compare(s, sequence=seq, methods=methods, out=out / s, config=config,
                           plots=True, progress=False, baseline_cam=baseline_cam, preset=preset)
        rows[s] = summ
        log.info(f"hybrid-vo: world {s}: " + ", ".join(
            f"{m} {'-' if r.get('t_rel') is None else round(r['t_rel'], 2)}" for m, r in summ["methods"].items()))
    text, agg = format_synthetic(rows, methods)
    res = {"sequences": rows, **agg}
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "report.md", text + "\n")
    write_json_atomic(out / "report.json", res)
    return {**res, "report_md": text}


def baseline_notes(rows: dict) -> list[str]:
    """The baseline's cameras over the runs ``rows`` (compare summaries), one line each."""
    cams = [summ["methods"]["baseline"]["camera"] for summ in rows.values()
            if "camera" in summ["methods"].get("baseline", {})]
    return sorted({camera_note(c) for c in cams})


def format_synthetic(rows: dict, methods: list[str]) -> tuple[str, dict]:
    """The markdown table of ``rows`` ({seq: compare summary}) and its aggregates: the mean
    t_rel / r_rel per method, the mean of the streams' mean NEES and the median of their
    median NEES, and the goals (fused at or below the best single stream per world, fused mean
    t_rel below 2 % and r_rel below 1 deg/100 m)."""
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"
    nees_ms = [m for m in methods if m in NEES_STREAMS]
    head = ["seq", "m"] + [f"{m} t_rel" for m in methods] + [f"{m} r_rel" for m in methods] + \
           [f"{m} NEES mean / med" for m in nees_ms]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    acc = {m: {"t_rel": [], "r_rel": []} for m in methods}
    nees_mean = {m: [] for m in NEES_STREAMS}
    nees_median = {m: [] for m in NEES_STREAMS}
    checks = {}
    for s, summ in rows.items():
        cell = lambda m, k: (summ["methods"].get(m) or {}).get(k)
        for m in methods:
            for k in ("t_rel", "r_rel"):
                if cell(m, k) is not None:
                    acc[m][k].append(cell(m, k))
        for m in NEES_STREAMS:
            if cell(m, "nees") is not None:
                nees_mean[m].append(cell(m, "nees"))
            if cell(m, "nees_median") is not None:
                nees_median[m].append(cell(m, "nees_median"))
        singles = [cell(m, "t_rel") for m in ALL_STREAMS if cell(m, "t_rel") is not None]
        if cell("fused", "t_rel") is not None and singles:
            checks[s] = bool(cell("fused", "t_rel") <= min(singles) + 1e-9)
        lines.append("| " + " | ".join([s, f(summ.get("path_length_m"), 0)]
                                       + [f(cell(m, "t_rel")) for m in methods]
                                       + [f(cell(m, "r_rel")) for m in methods]
                                       + [f"{f(cell(m, 'nees'), 1)} / {f(cell(m, 'nees_median'), 1)}"
                                          for m in nees_ms]) + " |")
    mean = {m: {k: (float(np.mean(v)) if v else None) for k, v in d.items()} for m, d in acc.items()}
    mnees = {m: (float(np.mean(v)) if v else None) for m, v in nees_mean.items()}
    mnees_med = {m: (float(np.median(v)) if v else None) for m, v in nees_median.items()}
    lines.append("| " + " | ".join(["mean", ""] + [f(mean[m]["t_rel"]) for m in methods]
                                   + [f(mean[m]["r_rel"]) for m in methods]
                                   + [f"{f(mnees[m], 1)} / {f(mnees_med[m], 1)}" for m in nees_ms]) + " |")
    fused = mean.get("fused", {})
    goals = {"fused_at_or_below_best_single_per_sequence": checks,
             "fused_mean_t_rel_below_2": None if fused.get("t_rel") is None else fused["t_rel"] < 2.0,
             "fused_mean_r_rel_below_1": None if fused.get("r_rel") is None else fused["r_rel"] < 1.0}
    text = "\n".join(lines) + "\n\nt_rel in %, r_rel in deg/100 m (KITTI devkit metric); " \
        "NEES: mean / median over the stream's accepted pairs, with the fusion-time multipliers " \
        "(calibrated: 6 / 5.35; mean row: mean of the means / median of the medians)\n" + \
        "".join(f"{n}\n" for n in baseline_notes(rows)) + "\ngoals: " + json.dumps(goals)
    return text, {"mean": mean, "mean_nees": mnees, "median_nees": mnees_med, "goals": goals}
