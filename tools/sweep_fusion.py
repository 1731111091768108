#!/usr/bin/env python
"""Choose the fusion's variance multipliers on synthetic *training* worlds.

The streams run once per world (``hybrid_vo.pipeline.run_pipeline``, cached under OUT/NN/);
then every combination of the grids below is fused again from the cached per-pair results
(no front end rerun) and scored by the KITTI metric. The best combination (lowest mean of
t_rel + r_rel over the worlds; t_rel in %, r_rel in deg/100 m) is printed as YAML for
``--config`` and written with the whole table to OUT/sweep.json and OUT/sweep.md.

    python tools/sweep_fusion.py                  # the 8 training worlds, 300 frames each
    python tools/sweep_fusion.py --seqs 00,02,08 --frames 300 --config my.yaml
    python tools/sweep_fusion.py --seqs 00,02,08,09 --trajectories ../shared/data/kitti/poses  # along the real drives

Grids: ``--lvo-rot`` / ``--lvo-trans`` (L-VO rotation / translation variance multipliers),
``--lvo-align`` (FusionConfig.lvo_align modes), ``--pnp-rot`` / ``--pnp-trans`` (PnP
stream), ``--skip-trans`` (stride-s skip factors' translation on top of PnP's), ``--road-trans``
(the road stream's length variance; 0 = the config's). The worlds are the training
sequences' with ``--seed`` (default TUNING_SEED, 50: worlds no shipped network was trained on). Keep the
test split (03-07, 10) out of this: it is for reporting (hybrid-vo eval synthetic).
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np



def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def sweep(seqs, frames, config, out: Path, grids: dict, seed: int = 0, trajectories=None,
          preset: str = "default") -> dict:
    import dataclasses

    from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
    from hybrid_vo.fusion.streams import fuse, stream_cov_scales
    from hybrid_vo.odometry.config import load_pipeline_config
    from hybrid_vo.pipeline import run_pipeline
    from hybrid_vo.datasets.factory import open_tuning_world

    cfg = load_pipeline_config(preset, config)
    cfg.run.progress = False
    runs = []
    for q in seqs:
        seq = open_tuning_world(q, frames, seed=seed, trajectories=trajectories)
        r = run_pipeline(seq, cfg, out_dir=out / q)
        runs.append((q, seq.poses, r))
        print(f"{q}: streams ready (depth {r.depth_source})", file=sys.stderr)
    def t_r(gt, est, q):
        k = kitti_odometry_errors(gt, est, q)
        return float(k.t_rel), float(k.r_rel)

    names = ["pnp_rot", "pnp_trans", "skip_trans", "lvo_rot", "lvo_trans", "lvo_align", "road_trans",
             "consistency_window", "consistency_gate", "road_anchor_window", "road_anchor_gate"]
    grids = {**grids, **{n: grids.get(n) or [getattr(cfg.fusion, n)]
                         for n in ("consistency_window", "consistency_gate", "road_anchor_window", "road_anchor_gate")}}
    rows = []
    for combo in itertools.product(*(grids[n] for n in names)):
        c = dict(zip(names, combo))
        per = {}
        for q, gt, r in runs:
            fcfg = dataclasses.replace(cfg.fusion, lvo_align=c["lvo_align"],
                                       pnp_cov_scale=(c["pnp_rot"], c["pnp_trans"]),
                                       skip_trans_scale=c["skip_trans"],
                                       lvo_cov_scale=(c["lvo_rot"], c["lvo_trans"]),
                                       road_cov_scale=(cfg.fusion.road_cov_scale[0],
                                                       c["road_trans"] or cfg.fusion.road_cov_scale[1]),
                                       consistency_window=int(c["consistency_window"]),
                                       consistency_gate=c["consistency_gate"],
                                       road_anchor_window=int(c["road_anchor_window"]),
                                       road_anchor_gate=c["road_anchor_gate"],
                                       streams=tuple(s for s in cfg.fusion.streams
                                                     if s in r.trajectories))
            scales = stream_cov_scales(fcfg, r.depth_source, cfg.pnp.method)  # as the pipeline fuses
            graph, _ = fuse(r.streams, fcfg, gt[0], scales=scales)
            per[q] = t_r(gt, graph.optimize(), q)
        t = float(np.mean([v[0] for v in per.values()]))
        rr = float(np.mean([v[1] for v in per.values()]))
        rows.append({**c, "t_rel": t, "r_rel": rr, "score": t + rr, "per_sequence": per})
    rows.sort(key=lambda x: x["score"])
    singles = {q: {s: t_r(gt, r.trajectories[s], q) for s in ("pnp", "lvo", "road") if s in r.trajectories}
               for q, gt, r in runs}
    best = rows[0]
    res = {"sequences": list(seqs), "seed": seed, "frames": frames, "config": config, "grids": grids,
           "trajectories": None if trajectories is None else str(trajectories),
           "best": best, "single_streams": singles, "rows": rows}
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / ".sweep.json.tmp"
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(out / "sweep.json")
    lines = ["| " + " | ".join(names + ["t_rel", "r_rel"]) + " |", "|" + "---|" * (len(names) + 2)]
    for x in rows[:15]:
        lines.append("| " + " | ".join([f"{x[n]:g}" if isinstance(x[n], float) else str(x[n]) for n in names] + [f"{x['t_rel']:.2f}", f"{x['r_rel']:.2f}"]) + " |")
    single_txt = "; ".join(f"{q}: " + ", ".join(f"{s} {v[0]:.2f}/{v[1]:.2f}" for s, v in d.items())
                           for q, d in singles.items())
    (out / "sweep.md").write_text("\n".join(lines) + f"\n\nsingle streams (t_rel/r_rel): {single_txt}\n")
    print("\n".join(lines))
    print(f"single streams (t_rel/r_rel): {single_txt}")
    print(f"fusion:\n  pnp_cov_scale: [{best['pnp_rot']:g}, {best['pnp_trans']:g}]\n"
          f"  skip_trans_scale: {best['skip_trans']:g}\n"
          f"  lvo_cov_scale: [{best['lvo_rot']:g}, {best['lvo_trans']:g}]\n"
          f"  lvo_align: {best['lvo_align']}\n"
          f"  road_cov_scale: [{cfg.fusion.road_cov_scale[0]:g}, {best['road_trans'] or cfg.fusion.road_cov_scale[1]:g}]\n"
          f"  consistency_window: {int(best['consistency_window'])}\n  consistency_gate: {best['consistency_gate']:g}\n"
          f"  road_anchor_window: {int(best['road_anchor_window'])}\n  road_anchor_gate: {best['road_anchor_gate']:g}")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seqs", default="00,01,02,08,09,11,12,13", help="synthetic training worlds")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=None,
                    help="world seed (default hybrid_vo.datasets.splits.TUNING_SEED: worlds no shipped network saw)")
    ap.add_argument("--preset", default="default", help="pipeline preset (fast, default, accurate)")
    ap.add_argument("--config", default=None, help="pipeline YAML (on top of the preset)")
    ap.add_argument("--trajectories", type=Path, default=None,
                    help="folder of KITTI pose files: worlds laid along these real trajectories (SEQ.txt) "
                         "instead of their generated drives")
    ap.add_argument("--out", type=Path, default=Path("runs/sweep_fusion"))
    ap.add_argument("--pnp-rot", default="1")
    ap.add_argument("--pnp-trans", default="1")
    ap.add_argument("--skip-trans", default="100")
    ap.add_argument("--lvo-rot", default="1,3,10")
    ap.add_argument("--lvo-trans", default="3,10,30,100")
    ap.add_argument("--lvo-align", default="none,scale,scale_rotation")
    ap.add_argument("--road-trans", default="0", help="road stream length-variance multipliers (0 = the config's)")
    ap.add_argument("--consistency-window", default="",
                    help="windows of the covariance consistency check (FusionConfig.consistency_window; 0 = off; "
                         "default: the config's)")
    ap.add_argument("--consistency-gate", default="", help="its gates (FusionConfig.consistency_gate; default: the config's)")
    ap.add_argument("--road-anchor-window", default="", help="windows of the road anchor (FusionConfig.road_anchor_window; "
                    "0 = off; default: the config's)")
    ap.add_argument("--road-anchor-gate", default="", help="its gates (FusionConfig.road_anchor_gate; default: the config's)")
    ap.add_argument("--allow-test-split", action="store_true",
                    help="let test-split worlds into the sweep (for diagnosis only)")
    a = ap.parse_args(argv)
    seqs = [s.strip() for s in a.seqs.split(",") if s.strip()]
    from hybrid_vo.datasets.splits import TUNING_SEED, refuse_test_split
    from hybrid_vo.errors import InputError

    if not a.allow_test_split:
        try:
            refuse_test_split(seqs, "choosing the fusion settings (--allow-test-split to diagnose anyway)")
        except InputError as exc:
            print(f"sweep_fusion: error: {exc}", file=sys.stderr)
            return 2

    grids = {"pnp_rot": floats(a.pnp_rot), "pnp_trans": floats(a.pnp_trans),
             "skip_trans": floats(a.skip_trans), "lvo_rot": floats(a.lvo_rot),
             "lvo_trans": floats(a.lvo_trans),
             "lvo_align": [x.strip() for x in a.lvo_align.split(",") if x.strip()],
             "road_trans": floats(a.road_trans), "consistency_window": floats(a.consistency_window),
             "consistency_gate": floats(a.consistency_gate), "road_anchor_window": floats(a.road_anchor_window),
             "road_anchor_gate": floats(a.road_anchor_gate)}
    try:
        sweep(seqs, a.frames, a.config, a.out, grids, seed=TUNING_SEED if a.seed is None else a.seed,
              trajectories=a.trajectories, preset=a.preset)
    except InputError as exc:
        print(f"sweep_fusion: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
