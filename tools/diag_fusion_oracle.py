#!/usr/bin/env python
"""What a perfect per-world scale would give the fusion (a diagnostic; it chooses nothing).

For each synthetic world: the PnP and fused t_rel / r_rel as run, then again with the PnP
stream and its skip factors rescaled by the world's true median scale ratio (an oracle no
real run has), and the PnP stream's length ratio over consecutive blocks of ``--block``
pairs, which shows a scale error that drifts along the run. Streams are cached (resumable)
under OUT/NN. Writes OUT/diag_fusion_oracle.json.

    python tools/diag_fusion_oracle.py                     # the test split, 300 frames each
    python tools/diag_fusion_oracle.py --seqs 03 --block 30
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path


from hybrid_vo.datasets.splits import PAPER_TEST  # noqa: E402

TEST_SPLIT = ",".join(PAPER_TEST)


def world(q: str, frames: int, out: Path, block: int) -> dict:
    import numpy as np

    from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
    from hybrid_vo.geometry.se3 import relative_poses
    from hybrid_vo.fusion.streams import dead_reckon, fuse
    from hybrid_vo.odometry.config import PipelineConfig
    from hybrid_vo.pipeline import run_pipeline
    from hybrid_vo.datasets.factory import open_synthetic_sequence

    cfg = PipelineConfig()
    cfg.run.progress = False
    seq = open_synthetic_sequence(q, frames=(0, frames), reason=None)
    gt = seq.poses
    r = run_pipeline(seq, cfg, out_dir=out / q)
    st = r.streams
    t_true = np.linalg.norm(relative_poses(gt)[:, :3, 3], axis=1)
    t_pnp = np.linalg.norm(st.T["pnp"][:, :3, 3], axis=1)
    m = st.ok["pnp"] & (t_true > 0.2)
    oracle = float(np.median(t_true[m] / t_pnp[m]))

    def scores(streams) -> dict:
        err = lambda P: (lambda k: (float(k.t_rel), float(k.r_rel)))(kitti_odometry_errors(gt, P, q))
        P, _ = dead_reckon(streams.T["pnp"], streams.ok["pnp"], gt[0])
        graph, _ = fuse(streams, cfg.fusion, gt[0], scales=r.cov_scales)
        return {"pnp": err(P), "fused": err(graph.optimize())}

    scaled = copy.deepcopy(st)
    for name in scaled.T:
        if name == "pnp" or name.startswith("pnp_s"):
            scaled.T[name][:, :3, 3] *= oracle
    blocks = [float(np.sum(t_pnp[a:a + block][st.ok["pnp"][a:a + block]])
                    / np.sum(t_true[a:a + block][st.ok["pnp"][a:a + block]]))
              for a in range(0, len(t_true), block)]
    return {"oracle_scale": oracle, "as_run": scores(st), "oracle": scores(scaled),
            "pnp_block_length_ratio": blocks}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seqs", default=TEST_SPLIT)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--block", type=int, default=30, help="pairs per block of the length ratios")
    ap.add_argument("--out", type=Path, default=Path("runs/diag_fusion_oracle"))
    a = ap.parse_args(argv)
    import numpy as np

    from hybrid_vo.errors import InputError

    res = {}
    try:
        for q in [f"{int(s):02d}" for s in a.seqs.split(",") if s.strip()]:
            w = res[q] = world(q, a.frames, a.out, a.block)
            f = lambda d: f"pnp {d['pnp'][0]:.2f}/{d['pnp'][1]:.2f} fused {d['fused'][0]:.2f}/{d['fused'][1]:.2f}"
            print(f"{q}: as run {f(w['as_run'])} | oracle scale x{w['oracle_scale']:.3f}: {f(w['oracle'])} | "
                  "PnP length ratio per block " + " ".join(f"{b:.2f}" for b in w["pnp_block_length_ratio"]),
                  flush=True)
    except InputError as exc:
        print(f"diag_fusion_oracle: error: {exc}", file=sys.stderr)
        return 2
    for key in ("as_run", "oracle"):
        mean = {s: np.mean([w[key][s][0] for w in res.values()]) for s in ("pnp", "fused")}
        print(f"mean t_rel {key}: pnp {mean['pnp']:.2f}, fused {mean['fused']:.2f}")
    a.out.mkdir(parents=True, exist_ok=True)
    tmp = a.out / ".diag_fusion_oracle.json.tmp"
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(a.out / "diag_fusion_oracle.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
