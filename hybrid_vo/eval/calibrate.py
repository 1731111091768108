"""Calibration runs (``hybrid-vo calibrate``): the PnP stream's covariance multipliers from
its NEES on synthetic worlds with ground truth (the maths: :mod:`hybrid_vo.fusion.calibration`).

The PnP stream (and its skip factors) runs with unscaled covariances on each world; the
multipliers that make each 3-dof block calibrated are the pooled mean NEES / 3 with SGBM or
ground-truth depth, or the median / 2.366 with learned depth (whose few gross failures rule
the mean). With learned depth the essential-mode keys are calibrated
(``pnp.essential_cov_scale_rot`` / ``_trans``), else ``pnp.cov_scale_*``; with skip strides also
``skip_cov_scale`` (the first skip stride's multiplier over stride 1's).
"""
from __future__ import annotations

import json
from pathlib import Path

from hybrid_vo.config import load_config
from hybrid_vo.datasets.factory import open_synthetic_sequence
from hybrid_vo.datasets.splits import TUNING_SEED, refuse_test_split
from hybrid_vo.errors import InputError
from hybrid_vo.fusion.calibration import block_nees, calibrate_strides, gt_relative
from hybrid_vo.streams import skip_stream

UNSCALED = {"pnp.cov_scale_rot": 1.0, "pnp.cov_scale_trans": 1.0, "pnp.essential_cov_scale_rot": 1.0,
            "pnp.essential_cov_scale_trans": 1.0, "skip_cov_scale": 1.0, "lvo.enabled": False}


def open_world(seq: str, frames: int, size=(320, 96), seed: int = 0):
    """Frames 0..frames-1 of the cached synthetic world (seq, seed)."""
    return open_synthetic_sequence(seq, frames=(0, int(frames)), size=size, seed=seed, reason=None)


def run_calibration(seqs: list[str], frames: int, config=None, out: Path = Path("runs/calibrate"),
                    seed: int = TUNING_SEED, log=None, allow_test_split: bool = False) -> dict:
    """Run the PnP stream unscaled on the synthetic worlds ``seqs`` (frames 0..frames-1, world
    ``seed``) and return the multipliers (also written to OUT/calibration.json):
    {<config key>: value, ..., "statistic", "pnp_method", "pairs_per_stride",
    "mean_nees_unscaled", "median_nees_unscaled", "sequences", "frames", "depth_source"}.
    The paper's test split is refused (InputError) unless ``allow_test_split``."""
    import numpy as np

    from hybrid_vo.odometry.config import PipelineConfig
    from hybrid_vo.pipeline import run_pipeline

    if not seqs:
        raise InputError("--seqs: give at least one sequence id")
    if not allow_test_split:
        refuse_test_split(seqs, "calibrating the covariances (--allow-test-split to diagnose anyway)")
    if frames < 3:
        raise InputError(f"--frames must be at least 3, got {frames}")
    out = Path(out)
    cfg = load_config(PipelineConfig, config, overrides=dict(UNSCALED))
    strides = [1] + sorted({int(x) for x in cfg.skip_strides if int(x) >= 2})
    acc = {s: {"rot": [], "trans": []} for s in strides}
    depth_kind = None
    for q in seqs:
        seq = open_world(q, frames, seed=seed)
        r = run_pipeline(seq, cfg, out_dir=out / f"calib_{q}", streams=("pnp",))
        depth_kind = r.depth_source
        st, P = r.streams, np.asarray(seq.poses)
        for s in strides:
            name = "pnp" if s == 1 else skip_stream(s)
            n = len(P) - s
            if n < 1:
                continue
            ok = st.status[name][:n].astype(str) == "ok"
            b = block_nees(st.T[name][:n], st.cov[name][:n], gt_relative(P, s), ok)
            for k in b:
                acc[s][k].append(b[k])
            if log is not None:
                log(f"{q} stride {s}: {int(ok.sum())} pairs, mean NEES rot {np.mean(b['rot']) if b['rot'].size else float('nan'):.2f}, "
                    f"trans {np.mean(b['trans']) if b['trans'].size else float('nan'):.2f} (depth: {depth_kind})")
    robust = depth_kind == "learned"
    cal = calibrate_strides(acc, robust)
    if cal["pairs"][1] == 0:
        raise InputError(f"no accepted PnP pair on {','.join(seqs)}: nothing to calibrate")
    keys = ("pnp.essential_cov_scale_rot", "pnp.essential_cov_scale_trans") if cfg.pnp.method != "pnp" \
        else ("pnp.cov_scale_rot", "pnp.cov_scale_trans")
    res = {keys[0]: cal["rot"], keys[1]: cal["trans"], "statistic": cal["statistic"],
           "pnp_method": cfg.pnp.method, "pairs_per_stride": cal["pairs"],
           "mean_nees_unscaled": cal["mean"], "median_nees_unscaled": cal["median"],
           "sequences": list(seqs), "frames": int(frames), "depth_source": depth_kind}
    if "skip_cov_scale" in cal:
        res["skip_cov_scale"] = cal["skip_cov_scale"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration.json").write_text(json.dumps(res, indent=2))
    return res


def calibration_yaml(res: dict) -> str:
    """The multipliers of :func:`run_calibration` as a YAML block for ``--config``."""
    pnp = {k.split(".", 1)[1]: v for k, v in res.items() if k.startswith("pnp.")}
    lines = ["pnp:"] + [f"  {k}: {v:.3g}" for k, v in pnp.items()]
    if "skip_cov_scale" in res:
        lines.append(f"skip_cov_scale: {res['skip_cov_scale']:.3g}")
    return "\n".join(lines)
