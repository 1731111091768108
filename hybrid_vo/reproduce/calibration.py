"""The calibrate stage of ``hybrid-vo reproduce``: the PnP, L-VO and road streams' covariance
multipliers from their NEES on the held-out tail of each training sequence."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from hybrid_vo.config import save_config
from hybrid_vo.datasets.entries import open_entry
from hybrid_vo.fusion.calibration import CHI2_MEDIAN, multiplier
from hybrid_vo.fusion.nees import nees
from hybrid_vo.fusion.streams import align_lvo
from hybrid_vo.geometry.se3 import relative_poses
from hybrid_vo.reproduce.recipes import base_config


def stage_calibrate(opt, budget, plan, out: Path) -> dict:
    """Median block NEES (rotation, translation) of the PnP stream (unscaled essential-mode
    multipliers) and of the aligned L-VO stream (unit lvo_cov_scale) on the held-out tails,
    divided by the chi2(3) median: the multipliers that make each block's median calibrated;
    and the road stream's median length NEES (unit road_cov_scale) over the chi2(1) median.
    The streams run as deployed (the road stream on, so PnP sees road-rescaled depth). Writes
    OUT/config.yaml with them and OUT/calibrate/calibration.json."""
    cfg = base_config(opt, out)
    streams = ("pnp", "lvo") + (("road",) if "road" in cfg.fusion.streams and cfg.road.enabled else ())
    acc, road_nees, used = _held_out_nees(opt, plan, out, _uncalibrated(cfg), streams)
    res = {"entries": used, "statistic": "median block NEES / chi2(3) median (2.366)"}
    for s, keys, current in (("pnp", ("pnp.essential_cov_scale_rot", "pnp.essential_cov_scale_trans"),
                              (cfg.pnp.essential_cov_scale_rot, cfg.pnp.essential_cov_scale_trans)),
                             ("lvo", ("fusion.lvo_cov_scale[0]", "fusion.lvo_cov_scale[1]"),
                              tuple(cfg.fusion.lvo_cov_scale))):
        res[s], val = _block_multipliers(acc[s], current)
        if s == "pnp":
            cfg.pnp = dataclasses.replace(cfg.pnp, essential_cov_scale_rot=val[0], essential_cov_scale_trans=val[1])
        else:
            cfg.fusion = dataclasses.replace(cfg.fusion, lvo_cov_scale=(val[0], val[1]))
    if "road" in streams:
        res["road"], val = _road_multiplier(road_nees, tuple(cfg.fusion.road_cov_scale))
        cfg.fusion = dataclasses.replace(cfg.fusion, road_cov_scale=val)
    save_config(cfg, out / "config.yaml")
    (out / "calibrate").mkdir(parents=True, exist_ok=True)
    (out / "calibrate" / "calibration.json").write_text(json.dumps(res, indent=2))
    return res


def _uncalibrated(cfg):
    """The pipeline config with unit multipliers for the streams calibrated here, no skip factors."""
    cal_cfg = dataclasses.replace(cfg)
    cal_cfg.pnp = dataclasses.replace(cfg.pnp, essential_cov_scale_rot=1.0, essential_cov_scale_trans=1.0)
    cal_cfg.fusion = dataclasses.replace(cfg.fusion, lvo_cov_scale=(1.0, 1.0), road_cov_scale=(1.0, 1.0))
    cal_cfg.skip_strides = ()
    cal_cfg.run = dataclasses.replace(cfg.run, progress=True)
    return cal_cfg


def _held_out_nees(opt, plan, out: Path, cal_cfg, streams):
    """The streams' NEES on the held-out tails with ground truth: ({"pnp"|"lvo": {"rot", "trans":
    [arrays]}}, [road length NEES arrays], the entries used)."""
    from hybrid_vo.pipeline import run_pipeline
    from hybrid_vo.road.measurement import length_nees

    acc = {"pnp": {"rot": [], "trans": []}, "lvo": {"rot": [], "trans": []}}
    road_nees, used = [], []
    for c in plan["calib"]:
        if not c["poses"]:
            continue
        seq = open_entry(Path(opt.root), c["entry"], tuple(opt.size))
        r = run_pipeline(seq, cal_cfg, out_dir=out / "calibrate" / c["seq"], streams=streams)
        st = align_lvo(r.streams, cal_cfg.fusion, len(seq) - 1)
        rel = relative_poses(seq.poses)
        if "road" in st.T:
            ok = np.asarray(st.ok["road"][: len(rel)], bool)
            if ok.any():
                road_nees.append(length_nees(st.T["road"][: len(rel)][ok], st.cov["road"][: len(rel)][ok], rel[ok]))
        for s in ("pnp", "lvo"):
            if s not in st.T:
                continue
            ok = np.asarray(st.ok[s][: len(rel)], bool)
            if ok.any():
                acc[s]["rot"].append(nees(st.T[s][: len(rel)][ok], st.cov[s][: len(rel)][ok], rel[ok], slice(0, 3)))
                acc[s]["trans"].append(nees(st.T[s][: len(rel)][ok], st.cov[s][: len(rel)][ok], rel[ok], slice(3, 6)))
        used.append(c["entry"])
    return acc, road_nees, used


def _block_multipliers(acc: dict, current: tuple) -> tuple[dict, tuple]:
    """(the report, the (rotation, translation) multipliers) of one stream's block NEES; the
    current ones where fewer than 2 pairs were held out or a multiplier degenerates."""
    r_ = np.concatenate(acc["rot"]) if acc["rot"] else np.zeros(0)
    t_ = np.concatenate(acc["trans"]) if acc["trans"] else np.zeros(0)
    if len(r_) < 2:
        return {"pairs": int(len(r_)), "scale": list(current),
                "note": "fewer than 2 held-out pairs: the default multipliers are kept"}, current
    val = (multiplier(r_, robust=True), multiplier(t_, robust=True))
    # a multiplier must stay positive; one of a degenerate (zero) NEES keeps the default
    val = tuple(v if v > 0 and np.isfinite(v) else d for v, d in zip(val, current))
    return {"pairs": int(len(r_)), "median_nees_rot": float(np.median(r_)),
            "median_nees_trans": float(np.median(t_)), "scale": list(val)}, val


def _road_multiplier(road_nees: list, current: tuple) -> tuple[dict, tuple]:
    """(the report, road_cov_scale) from the road stream's length NEES (median over the chi2(1)
    median); the current one with fewer than 2 measured pairs."""
    n = np.concatenate(road_nees) if road_nees else np.zeros(0)
    val = float(np.median(n)) / CHI2_MEDIAN[1] if len(n) >= 2 else 0.0
    if not (val > 0 and np.isfinite(val)):
        return {"pairs": int(len(n)), "scale": list(current),
                "note": "fewer than 2 held-out pairs the road measured: the default multipliers are kept"}, current
    return {"pairs": int(len(n)), "median_nees_length": float(np.median(n)),
            "statistic": "median length NEES / chi2(1) median (0.455)", "scale": [current[0], val]}, (current[0], val)
