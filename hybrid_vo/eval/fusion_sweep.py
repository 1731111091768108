"""Fusion sweeps (``hybrid-vo tune fusion``): the fusion's variance multipliers, consistency
check and road anchor chosen on synthetic *training* worlds.

The streams run once per world (:func:`hybrid_vo.pipeline.run_pipeline`, cached under OUT/NN/);
then every combination of the grids is fused again from the cached per-pair results (no front
end rerun, :func:`hybrid_vo.fusion.streams.fuse` with the pipeline's own covariance scales) and
scored by the KITTI metric. The best combination is the lowest mean of t_rel + r_rel over the
worlds (t_rel in %, r_rel in deg/100 m). The paper's test split (03-07, 10) reports the results
and is refused (:func:`hybrid_vo.datasets.splits.refuse_test_split`) unless asked for.
"""
from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.factory import open_tuning_world
from hybrid_vo.datasets.splits import TUNING_SEED, refuse_test_split
from hybrid_vo.errors import InputError
from hybrid_vo.eval.kitti_metric import kitti_odometry_errors, trajectory_distances
from hybrid_vo.fusion.streams import LVO_ALIGN_MODES, fuse, stream_cov_scales
from hybrid_vo.io.atomic import write_json_atomic, write_text_atomic

# the grid axes, in the order of the table's columns; each is a list of values
GRID_NAMES = ("pnp_rot", "pnp_trans", "skip_trans", "lvo_rot", "lvo_trans", "lvo_align", "road_trans",
              "consistency_window", "consistency_gate", "road_anchor_window", "road_anchor_gate")
# axes an empty grid leaves at the config's value
CONFIG_DEFAULT_AXES = ("consistency_window", "consistency_gate", "road_anchor_window", "road_anchor_gate")
SINGLE_STREAMS = ("pnp", "lvo", "road")


def parse_grid(text: str, option: str) -> list[float]:
    """'1,3,10' -> [1.0, 3.0, 10.0] ('' -> []); InputError naming ``option`` otherwise."""
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{option} takes comma-separated numbers, got {text!r}") from None


def parse_align_modes(text: str) -> list[str]:
    """'none,scale' -> ['none', 'scale']: FusionConfig.lvo_align modes (InputError on others)."""
    modes = [x.strip() for x in text.split(",") if x.strip()]
    bad = [m for m in modes if m not in LVO_ALIGN_MODES]
    if bad or not modes:
        raise InputError(f"--lvo-align takes a comma list of {', '.join(LVO_ALIGN_MODES)}, got {text!r}")
    return modes


def _t_r(gt: np.ndarray, est: np.ndarray, seq: str) -> tuple[float, float]:
    """(t_rel %, r_rel deg/100 m) of est against gt, the KITTI devkit's."""
    k = kitti_odometry_errors(gt, est, seq)
    return float(k.t_rel), float(k.r_rel)


def _open_worlds(seqs, frames: int, seed: int, trajectories) -> list:
    """The synthetic worlds (frames 0..frames-1), each long enough for the KITTI metric."""
    worlds = []
    for q in seqs:
        seq = open_tuning_world(q, frames, seed=seed, trajectories=trajectories)
        if kitti_odometry_errors(seq.poses, seq.poses).segments == 0:
            metres = float(trajectory_distances(np.asarray(seq.poses))[-1])
            raise InputError(f"--frames {frames}: world {q} covers {metres:.0f} m, no segment of the KITTI "
                             "metric (100 m and more) to score: give more frames")
        worlds.append((q, seq))
    return worlds


def run_streams(seqs, frames: int, cfg, out: Path, seed: int, trajectories=None, log=None) -> list:
    """Run the pipeline's streams once per world -> [(world id, gt poses (N, 4, 4), PipelineResult)]
    (each cached under OUT/<world>/)."""
    from tqdm import tqdm

    from hybrid_vo.pipeline import run_pipeline

    runs = []
    worlds = _open_worlds(seqs, frames, seed, trajectories)
    for q, seq in tqdm(worlds, desc="streams", unit="world", disable=len(worlds) < 2):
        r = run_pipeline(seq, cfg, out_dir=out / q)
        runs.append((q, seq.poses, r))
        if log is not None:
            log(f"{q}: streams ready (depth {r.depth_source})")
    return runs


def fusion_config(base, combo: dict, streams: tuple[str, ...]):
    """``base`` (FusionConfig) with one grid point ``combo`` ({GRID_NAMES: value}) on it and the
    given ``streams``; road_trans 0 keeps the config's road length multiplier."""
    return dataclasses.replace(base, lvo_align=combo["lvo_align"],
                               pnp_cov_scale=(combo["pnp_rot"], combo["pnp_trans"]),
                               skip_trans_scale=combo["skip_trans"],
                               lvo_cov_scale=(combo["lvo_rot"], combo["lvo_trans"]),
                               road_cov_scale=(base.road_cov_scale[0], combo["road_trans"] or base.road_cov_scale[1]),
                               consistency_window=int(combo["consistency_window"]),
                               consistency_gate=combo["consistency_gate"],
                               road_anchor_window=int(combo["road_anchor_window"]),
                               road_anchor_gate=combo["road_anchor_gate"], streams=streams)


def score_grid(runs: list, cfg, grids: dict) -> list[dict]:
    """Every grid point fused again on every run -> rows {axis: value, "t_rel", "r_rel", "score"
    (their sum), "per_sequence": {world: (t_rel, r_rel)}}, best (lowest score) first."""
    from tqdm import tqdm

    rows = []
    combos = list(itertools.product(*(grids[n] for n in GRID_NAMES)))
    for combo in tqdm(combos, desc="fusion grid", unit="point", disable=len(combos) < 2):
        c = dict(zip(GRID_NAMES, combo))
        per = {}
        for q, gt, r in runs:
            fcfg = fusion_config(cfg.fusion, c, tuple(s for s in cfg.fusion.streams if s in r.trajectories))
            scales = stream_cov_scales(fcfg, r.depth_source, cfg.pnp.method)  # as the pipeline fuses
            graph, _ = fuse(r.streams, fcfg, gt[0], scales=scales)
            per[q] = _t_r(gt, graph.optimize(), q)
        t = float(np.mean([v[0] for v in per.values()]))
        rr = float(np.mean([v[1] for v in per.values()]))
        rows.append({**c, "t_rel": t, "r_rel": rr, "score": t + rr, "per_sequence": per})
    rows.sort(key=lambda x: x["score"])
    return rows


def run_fusion_sweep(seqs, frames: int, config: str | None, out: Path, grids: dict, seed: int = TUNING_SEED,
                     trajectories=None, preset: str = "default", allow_test_split: bool = False,
                     log=None) -> tuple[dict, str]:
    """Sweep the fusion over ``grids`` ({GRID_NAMES: [values]}; an empty CONFIG_DEFAULT_AXES grid
    is the config's value) on the synthetic worlds ``seqs`` -> (the sweep as written to
    OUT/sweep.json: sequences, seed, frames, config, grids, trajectories, best, single_streams,
    rows; the best settings as YAML for ``--config``). Also writes OUT/sweep.md."""
    from hybrid_vo.odometry.config import load_pipeline_config

    if not seqs:
        raise InputError("--seqs: give at least one synthetic training world")
    if not allow_test_split:
        refuse_test_split(seqs, "choosing the fusion settings (--allow-test-split to diagnose anyway)")
    empty = [n for n in GRID_NAMES if n not in CONFIG_DEFAULT_AXES and not grids.get(n)]
    if empty:
        raise InputError(f"--{empty[0].replace('_', '-')}: give at least one value")
    if frames < 2:
        raise InputError(f"--frames must be at least 2, got {frames}")
    cfg = load_pipeline_config(preset, config)
    cfg.run.progress = False
    out = Path(out)
    runs = run_streams(seqs, frames, cfg, out, seed, trajectories, log)
    grids = {**grids, **{n: grids.get(n) or [getattr(cfg.fusion, n)] for n in CONFIG_DEFAULT_AXES}}
    rows = score_grid(runs, cfg, grids)
    singles = {q: {s: _t_r(gt, r.trajectories[s], q) for s in SINGLE_STREAMS if s in r.trajectories}
               for q, gt, r in runs}
    res = {"sequences": list(seqs), "seed": seed, "frames": frames, "config": config, "grids": grids,
           "trajectories": None if trajectories is None else str(trajectories),
           "best": rows[0], "single_streams": singles, "rows": rows}
    _write(res, out)
    return res, fusion_yaml(rows[0], cfg.fusion.road_cov_scale)


def _write(res: dict, out: Path) -> None:
    """OUT/sweep.json and OUT/sweep.md, each atomically (temporary file + rename)."""
    write_json_atomic(out / "sweep.json", res)
    write_text_atomic(out / "sweep.md", f"{sweep_table(res)}\n\n{single_streams_line(res)}\n")


def sweep_table(res: dict, top: int = 15) -> str:
    """The ``top`` best rows of the sweep as a Markdown table (grid axes, t_rel, r_rel)."""
    lines = ["| " + " | ".join(list(GRID_NAMES) + ["t_rel", "r_rel"]) + " |", "|" + "---|" * (len(GRID_NAMES) + 2)]
    for x in res["rows"][:top]:
        cells = [f"{x[n]:g}" if isinstance(x[n], float) else str(x[n]) for n in GRID_NAMES]
        lines.append("| " + " | ".join(cells + [f"{x['t_rel']:.2f}", f"{x['r_rel']:.2f}"]) + " |")
    return "\n".join(lines)


def single_streams_line(res: dict) -> str:
    """Each world's single streams' t_rel / r_rel on one line."""
    txt = "; ".join(f"{q}: " + ", ".join(f"{s} {v[0]:.2f}/{v[1]:.2f}" for s, v in d.items())
                    for q, d in res["single_streams"].items())
    return f"single streams (t_rel/r_rel): {txt}"


def fusion_yaml(best: dict, road_cov_scale: tuple[float, float]) -> str:
    """The grid point ``best`` as a ``fusion:`` YAML block for ``--config`` (road_trans 0: the
    config's ``road_cov_scale``)."""
    return (f"fusion:\n  pnp_cov_scale: [{best['pnp_rot']:g}, {best['pnp_trans']:g}]\n"
            f"  skip_trans_scale: {best['skip_trans']:g}\n"
            f"  lvo_cov_scale: [{best['lvo_rot']:g}, {best['lvo_trans']:g}]\n"
            f"  lvo_align: {best['lvo_align']}\n"
            f"  road_cov_scale: [{road_cov_scale[0]:g}, {best['road_trans'] or road_cov_scale[1]:g}]\n"
            f"  consistency_window: {int(best['consistency_window'])}\n"
            f"  consistency_gate: {best['consistency_gate']:g}\n"
            f"  road_anchor_window: {int(best['road_anchor_window'])}\n"
            f"  road_anchor_gate: {best['road_anchor_gate']:g}")
