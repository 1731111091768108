"""Learning curves on the real development clips (:func:`hybrid_vo.io.paths.shared_data_dir`): what more real data buys.

depth: the depth network trained from scratch (stereo self-supervision + SGBM teacher, a fixed
number of steps) on 20, 50, 100 and all real stereo pairs, KITTI 00 left out; AbsRel against
KITTI 00's velodyne (frames 0-9, camera 2, full resolution; metric and median-scaled).
lvo: the shipped L-VO fine-tuned (fixed steps) on 0, 9, 18, 27 real pairs of 02, 08, 09 with the
pipeline's DIS flow and shipped depth; per-pair error on clip 01 (frames 0-50, grey camera 0),
which no L-VO here was trained on.

    hybrid-vo train curve depth --steps 250 --out runs/curve
    hybrid-vo train curve lvo --steps 40 --out runs/curve

Each point's row is written to OUT/<what>_curve.json as soon as it is measured (atomically), and
a rerun with the same --steps skips the points already there (an interrupted curve loses at most
the point in progress). OUT/<what>_curve.png plots the rows.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from hybrid_vo.config import load_config
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.errors import InputError
from hybrid_vo.eval.depth_metrics import depth_errors
from hybrid_vo.io.atomic import write_figure_atomic, write_json_atomic
from hybrid_vo.io.paths import shared_data_dir
from hybrid_vo.lvo.data import PairDataset
from hybrid_vo.lvo.train import predict_dataset, train_lvo
from hybrid_vo.lvo.train_config import load_train_config
from hybrid_vo.lvo.train_data import real_entry_sets

log = logging.getLogger(__name__)

RAW = "2011_09_26/2011_09_26_drive_0001_sync"
# nested subsets of the real stereo pairs (00 excluded): (stereo entries, raw step or 0)
DEPTH_SUBSETS = {
    20: (["02/2", "08/2"], 0),
    50: (["02/2", "08/2", "09/2", "01/0/0:20"], 0),
    100: (["02/2", "08/2", "09/2", "01/2", "01/0/0:51"], 12),    # 91 + 9 raw frames
    199: (["02/2", "08/2", "09/2", "01/2", "01/0/0:51"], 1),     # all: 91 + 108 raw frames
}


def eval_depth_00(weights: str | Path | None) -> dict:
    """AbsRel (metric and median-scaled) of the depth network against KITTI 00's velodyne."""
    from hybrid_vo.frontend.depth import load_depth_predictor

    seq = KittiOdometry(shared_data_dir() / "kitti", "00", camera=2, size=None)
    pred = load_depth_predictor(weights)
    P, G = [], []
    for i in range(len(seq)):
        P.append(pred.predict(seq.image(i), seq.intrinsics))
        G.append(seq.velodyne_depth(i, full_resolution=True))
    P, G = np.stack(P), np.stack(G)
    m = depth_errors(P, G)
    ms = depth_errors(P, G, median_scaling=True)
    return {"abs_rel": m["abs_rel"], "a1": m["a1"], "abs_rel_median_scaled": ms["abs_rel"], "n": m["n"]}


def run_points(path: Path, steps: int, points, measure) -> list[dict]:
    """The curve's rows, one per point in ``points`` (keys of the "pairs" column), in order:
    rows already in ``path`` (a JSON list) for the same ``steps`` are kept, the others are
    ``measure(point)`` (a dict) and ``path`` is rewritten atomically after each."""
    done = {}
    if path.is_file():
        for r in json.loads(path.read_text()):
            if r.get("steps") == steps:
                done[str(r["pairs"])] = r
    rows = []
    for p in points:
        r = done.get(str(p))
        if r is None:
            r = {"pairs": p, "steps": steps, **measure(p)}
            log.info("curve point: %s", json.dumps(r))
        rows.append(r)
        write_json_atomic(path, rows)
    return rows


def plot_curve(rows: list[dict], what: str, path: Path) -> None:
    """The learning curve's PNG: the error against the number of real training pairs (the
    0-pair / shipped row as a dashed line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = {"depth": [("abs_rel", "AbsRel (metric)"), ("abs_rel_median_scaled", "AbsRel (median-scaled)")],
            "lvo": [("trans_err_pct", "translation error, % of the step")]}[what]
    base = [r for r in rows if r["pairs"] in ("shipped", 0)]
    pts = [r for r in rows if r["pairs"] not in ("shipped", 0)]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for (k, label), c in zip(keys, ("C0", "C1")):
        ax.plot([r["pairs"] for r in pts], [r[k] for r in pts], "o-", color=c, label=label)
        for r in base:
            ax.axhline(r[k], color=c, ls="--", lw=1, label=f"{label}, shipped")
    ax.set_xlabel("real training pairs")
    ax.set_ylabel("error")
    steps = sorted({r.get("steps") for r in pts} - {None})
    ax.set_title(f"{what}: {', '.join(map(str, steps))} steps a point")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    write_figure_atomic(fig, path, dpi=120)
    plt.close(fig)


def depth_curve(steps: int, out: Path, counts) -> list[dict]:
    from hybrid_vo.frontend.depth_train import DepthTrainConfig, train_depth

    def measure(n):
        if n == "shipped":
            return eval_depth_00(None)
        entries, raw_step = DEPTH_SUBSETS[n]
        cfg = load_config(DepthTrainConfig, None, {
            "epochs": 1000, "max_steps": steps, "batch_size": 4, "threads": 2, "w_synth": 0.0, "w_mono": 0.0,
            "w_stereo": 1.0, "w_sgbm": 1.0, "data.stereo": entries, "data.raw_drives": [RAW] if raw_step else [],
            "data.raw_step": max(1, raw_step), "data.val": [], "log_every": 50})
        run = out / f"depth_{n}"
        t0 = time.monotonic()
        train_depth(cfg, run, resume=(run / "last.pt").is_file(), progress=False)  # a point cut short goes on
        return {"wall_s": time.monotonic() - t0, **eval_depth_00(run / "last.pt")}

    return run_points(out / "depth_curve.json", steps, ["shipped", *counts], measure)


def lvo_curve(steps: int, out: Path, counts) -> list[dict]:
    from hybrid_vo.lvo.predictor import SHIPPED, load_lvo_checkpoint

    cache = out / "lvo_cache"
    base = {"data.kitti_root": str(shared_data_dir() / "kitti"), "data.real_depth": "predicted",
            "data.cache_dir": str(cache)}
    test_cfg = load_train_config(None, base)
    test = PairDataset(real_entry_sets(test_cfg.data, ["01/0/0:51"], cache, progress=False))

    def per_pair(model) -> dict:
        trans, rot, t, e = predict_dataset(model, test)
        t_pred = np.stack([trans[:, 0], trans[:, 5], trans[:, 1]], 1)
        err = np.linalg.norm(t_pred - t, axis=1)
        return {"trans_err_m": float(err.mean()),
                "trans_err_pct": float(100 * np.mean(err / np.maximum(np.linalg.norm(t, axis=1), 1e-6))),
                "rot_err_deg": float(np.rad2deg(np.sqrt(np.mean(np.sum((rot - e) ** 2, 1)))))}

    pools = {9: ["02/2"], 18: ["02/2", "08/2"], 27: ["02/2", "08/2", "09/2"]}

    def measure(n):
        if n == 0:
            return per_pair(load_lvo_checkpoint(SHIPPED["3d"])[0])
        cfg = load_train_config(None, {**base, "epochs": 1000, "max_steps": steps, "batch_size": 9,
                                       "data.synth_windows": 0, "data.real_seqs": pools[n],
                                       "init_weights": str(SHIPPED["3d"]), "sigma_warmup_steps": 0,
                                       "log_every": 50})
        run = out / f"lvo_{n}"
        t0 = time.monotonic()
        train_lvo(cfg, run, resume=(run / "last.pt").is_file(), log=lambda *a: None)
        wall = time.monotonic() - t0
        return {"wall_s": wall, **per_pair(load_lvo_checkpoint(run / "lvo_3d.pt")[0])}

    return run_points(out / "lvo_curve.json", steps, [0, *counts], measure)


def run_curve(what: str, steps: int, out: Path, counts: list[int] | None = None) -> list[dict]:
    """The ``what`` ("depth" or "lvo") curve's rows at ``steps`` steps a point, resumed from and
    written to OUT/<what>_curve.json, plotted to OUT/<what>_curve.png; counts: the points (default
    every depth subset, or 9, 18, 27 real L-VO pairs)."""
    if what not in ("depth", "lvo"):
        raise InputError(f"the curve is depth or lvo, got {what!r}")
    if steps < 1:
        raise InputError(f"--steps must be at least 1, got {steps}")
    if what == "depth":
        counts = counts or sorted(DEPTH_SUBSETS)
        unknown = sorted(set(counts) - set(DEPTH_SUBSETS))
        if unknown:
            raise InputError(f"--counts: the depth subsets are {sorted(DEPTH_SUBSETS)}, not {unknown}")
        out.mkdir(parents=True, exist_ok=True)
        rows = depth_curve(steps, out, counts)
    else:
        out.mkdir(parents=True, exist_ok=True)
        rows = lvo_curve(steps, out, counts or [9, 18, 27])
    plot_curve(rows, what, out / f"{what}_curve.png")
    return rows
