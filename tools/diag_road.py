#!/usr/bin/env python
"""How good the road-plane scale cue (hybrid_vo.road) is on real and synthetic frames.

Per pair k -> k+1 at 320x96: DIS flow (fast preset, forward and backward), the learned depth of
frame k (shipped weights), the PnP stream (``PnPConfig`` defaults: essential mode, LK-refined
correspondences) for the rotation and translation direction. The road cue then reads

- ``tv_sparse``: the two-view triangulation (|t| = 1) of the pipeline's own correspondences
  that fall in the road region; scale error = s / |t_true| - 1;
- ``tv_dense``: the same with every 2nd road-region pixel's DIS flow (forward-backward checked);
- ``tv_dense_klt``: those dense targets refined by Lucas-Kanade;
- ``tv_homog``: the plane sweep / Gauss-Newton of the road homography between the two images
  (:func:`fit_road_homography`) with the PnP motion and the normal tracked on the learned
  depth; ``tv_homog_gated``: the same planes through :func:`two_view_tracker` (the metric step
  gated against the tracked speed, as :class:`RoadStream` runs it); ``tv_homog_prior``: the
  same with the configured pitch as the normal;
- ``depth``: the learned depth's road-region pixels; factor error = f / f_true - 1 with
  f_true = |t_true| / |t_PnP| (PnP's scale comes from the learned depth) and, on synthetic
  worlds, also against the ground-truth depth (``depth_vs_gt``: f_true = median of gt / learned
  over the road pixels; ``depth_vs_gt_all``: over every pixel with ground truth 1-60 m).

Each input has its own :class:`RoadTracker`. Printed per clip and pooled: pairs, flagged rate,
median / 90th percentile |error| over the pairs not flagged, the same over the flagged pairs
(their plane's raw scale), the share under 5 % and 10 %, median z = error / predicted std, and
the status counts. Moving pairs only (|t_true| > 0.2 m). Writes OUT/diag_road.json.

    python tools/diag_road.py                                   # the real KITTI clips
    python tools/diag_road.py --synthetic 00,02,08 --frames 100 # training worlds only
    python tools/diag_road.py --kitti '' --synthetic 00 --frames 300 --seed 50
    python tools/diag_road.py --set height_from=plane          # a RoadConfig override
    python tools/diag_road.py --sgbm-plane --clips 01,02,08,09,raw   # the road SGBM stereo sees

``--sgbm-plane`` fits the road plane (:func:`fit_road_plane`, no bend limit) to each frame's
SGBM stereo depth over the road region: its pitch, its height below the camera and its near/far
bend, against the camera height the cues assume; then, per pair with the ground-truth motion,
the road homography's length ratio s / |t_true| along the prior pitch, along a sweep of pitches
(``--pitches``) and along the SGBM plane's own normal, and how the stereo motion (SGBM depth +
PnP) agrees with the ground truth's in length, direction and rotation (a check of the clip's
poses). It also prints how far ahead the lowest image row meets the prior road plane. Writes
OUT/sgbm_plane.json.

Real clips (../shared/data/kitti): 01 frames 0-50 grey (camera 0), 02 / 08 / 09 frames 0-9
colour (camera 2). Not 00: its images do not match its poses.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from hybrid_vo.datasets.shared import shared_data_dir

KITTI = str(shared_data_dir() / "kitti")
RAW_DRIVE = "2011_09_26_drive_0001_sync"   # ``--clips raw`` (--sgbm-plane): its 108 grey stereo pairs
CLIPS = {"01": (0, (0, 51)), "02": (2, (0, 10)), "08": (2, (0, 10)), "09": (2, (0, 10))}
INPUTS = ("tv_sparse", "tv_dense", "tv_dense_klt", "tv_homog", "tv_homog_gated", "tv_homog_prior", "depth",
          "depth_vs_gt",
          "depth_vs_gt_all")
# the PnP stream's own length error |t_PnP| / |t_true| - 1, for reference (``pnp`` row)


def run_clip(seq, cfg, cfg_tv=None) -> dict:
    """{input: list of per-pair records} on one sequence (cfg_tv: the two-view inputs' config)."""
    import numpy as np

    from hybrid_vo.frontend.depth import load_depth_predictor
    from hybrid_vo.frontend.flow import make_flow_estimator, to_grey
    from hybrid_vo.geometry.correspondences import refine_with_klt, select_correspondences
    from hybrid_vo.geometry.pnp import estimate_relative_pose
    from hybrid_vo.geometry.pnp_types import PnPConfig
    from hybrid_vo.road import (RoadTracker, dense_road_matches, fit_road_homography, fit_road_plane,
                                         points_from_depth, two_view_tracker,
                                         points_from_two_view, road_region)
    from hybrid_vo.geometry.se3 import relative_poses

    intr = seq.intrinsics
    flow_est = make_flow_estimator("dis", preset="fast")
    depth_pred = load_depth_predictor(None)
    pcfg = PnPConfig()
    region = road_region(intr, cfg)
    cfg_tv = cfg_tv or cfg
    trackers = {k: RoadTracker(cfg, track_height=True) if k.startswith("depth") else RoadTracker(cfg_tv)
                for k in INPUTS}
    trackers["tv_homog_gated"] = two_view_tracker(cfg_tv)
    t_true = np.linalg.norm(relative_poses(seq.poses)[:, :3, 3], axis=1)
    out = {k: [] for k in INPUTS + ("pnp",)}
    img = seq.image(0)
    depth = np.asarray(depth_pred.predict(img, intr), np.float64)
    for k in range(len(seq) - 1):
        img1 = seq.image(k + 1)
        g0, g1 = to_grey(img), to_grey(img1)
        fw, bw = flow_est(img, img1), flow_est(img1, img)
        moving = seq.moving_mask(k)
        p = estimate_relative_pose(fw, depth, intr, flow_bw=bw, moving_mask=moving, cfg=pcfg,
                                   grey_k=g0, grey_k1=g1)
        base = {"k": k, "t_true": float(t_true[k]), "pnp_ok": bool(p.ok), "pnp_status": p.status,
                "t_pnp": float(np.linalg.norm(p.T_rel[:3, 3]))}
        err_pnp = base["t_pnp"] / t_true[k] - 1 if t_true[k] > 0 else float("nan")
        out["pnp"].append({**base, "ok": bool(p.ok), "status": p.status, "err": err_pnp, "rel_std": float("nan")})
        if p.ok and base["t_pnp"] > 1e-6:
            R = p.T_rel[:3, :3].T
            t = -R @ p.T_rel[:3, 3]
            t /= np.linalg.norm(t)
            corr = select_correspondences(fw, depth, flow_bw=bw, moving_mask=moving, grid=pcfg.grid,
                                          per_cell=pcfg.per_cell, fb_thresh=pcfg.fb_thresh_px,
                                          min_depth=pcfg.min_depth, max_depth=pcfg.max_depth,
                                          keep_no_depth=True)
            corr = refine_with_klt(corr, g0, g1, win=pcfg.klt_win, levels=pcfg.klt_levels,
                                   fb_px=pcfg.klt_fb_px, symmetric=pcfg.klt_symmetric)
            dense = dense_road_matches(fw, region, flow_bw=bw, stride=cfg.dense_stride, moving_mask=moving)
            dense_klt = refine_with_klt(dense, g0, g1, win=pcfg.klt_win, levels=pcfg.klt_levels,
                                        fb_px=1.0, symmetric=pcfg.klt_symmetric)
            for name, nrm in (("tv_homog", trackers["depth"].normal), ("tv_homog_prior", None)):
                plane = fit_road_homography(img, img1, R, t, intr, region, nrm, cfg_tv, moving)
                rs = trackers[name].update(plane, gate_normal=False)
                out[name].append({**base, **record(rs, cfg_tv, truth=t_true[k], n_points=plane.n_candidates)})
                if name == "tv_homog":   # the same plane through RoadStream's step-gated tracker
                    rs = trackers["tv_homog_gated"].update(plane, gate_normal=False)
                    out["tv_homog_gated"].append({**base, **record(rs, cfg_tv, truth=t_true[k],
                                                                   n_points=plane.n_candidates)})
            for name, c in (("tv_sparse", corr), ("tv_dense", dense), ("tv_dense_klt", dense_klt)):
                X, uv, w = points_from_two_view(c.uv_k, c.uv_k1, R, t, intr, region, cfg_tv.min_parallax_deg)
                rs = trackers[name].step(X, w, region.cells_of(uv), region.n_cells)
                out[name].append({**base, **record(rs, cfg_tv, truth=t_true[k], n_points=len(X))})
        Xd, uvd = points_from_depth(depth, intr, region, cfg.dense_stride, moving)
        gt_depth = seq.depth(k)
        if gt_depth is not None:   # how planar the true road is: the ground-truth depth's fit
            Xg, uvg = points_from_depth(gt_depth, intr, region, cfg.dense_stride, moving)
            gp = fit_road_plane(Xg, None, dataclasses.replace(cfg, max_bend_deg=90.0))
            base["gt_bend_deg"] = float(gp.bend_deg)
            base["gt_height"] = float(gp.height)
        for name in ("depth", "depth_vs_gt", "depth_vs_gt_all"):
            if name != "depth" and gt_depth is None:
                continue
            rs = trackers[name].step(Xd, None, region.cells_of(uvd), region.n_cells)
            if name == "depth":
                truth = t_true[k] / base["t_pnp"] if p.ok and base["t_pnp"] > 1e-6 else float("nan")
            else:
                m = (gt_depth > 1.0) & (gt_depth < 60.0) & (depth > 0)
                if name == "depth_vs_gt":
                    m &= region.mask
                truth = float(np.median(gt_depth[m] / depth[m])) if m.any() else float("nan")
            out[name].append({**base, **record(rs, cfg, truth=truth, n_points=len(Xd))})
        img = img1
        depth = np.asarray(depth_pred.predict(img, intr), np.float64)
    return out


def record(rs, cfg, truth: float, n_points: int) -> dict:
    """One pair's figures: its scale (raw from the plane when flagged), error against truth."""
    import numpy as np

    raw = cfg.camera_height_m / rs.height if np.isfinite(rs.height) and rs.height > 0 else float("nan")
    s = rs.scale if rs.ok else raw
    err = s / truth - 1.0 if np.isfinite(truth) and truth > 0 else float("nan")
    return {"ok": bool(rs.ok), "status": rs.status, "scale": float(s), "truth": float(truth),
            "err": float(err), "rel_std": float(rs.rel_std) if rs.ok else float("nan"),
            "n_points": int(n_points), "n_inliers": int(rs.n_inliers),
            "coverage": float(rs.coverage), "bend_deg": float(rs.bend_deg),
            "pitch": float(-np.arctan2(rs.normal[2], rs.normal[1]))}


def summarise(recs: list[dict]) -> dict:
    import numpy as np

    recs = [r for r in recs if r["t_true"] > 0.2]
    if not recs:
        return {"pairs": 0}
    ok = np.array([r["ok"] for r in recs])
    err = np.abs(np.array([r["err"] for r in recs]))
    z = np.array([r["err"] / r["rel_std"] if r["ok"] else np.nan for r in recs])
    statuses: dict = {}
    for r in recs:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1

    def stats(e):
        e = e[np.isfinite(e)]
        if not len(e):
            return {"n": 0}
        return {"n": int(len(e)), "median": float(np.median(e)), "p90": float(np.percentile(e, 90)),
                "max": float(e.max()), "under_5": float(np.mean(e < 0.05)), "under_10": float(np.mean(e < 0.10))}

    return {"pairs": len(recs), "flagged": float(1 - ok.mean()), "ok": stats(err[ok]),
            "flagged_raw": stats(err[~ok]), "all_raw": stats(err),
            "median_abs_z": float(np.nanmedian(np.abs(z))) if np.isfinite(z).any() else float("nan"),
            "status": statuses}


def fmt(name: str, s: dict) -> str:
    if not s.get("pairs"):
        return f"{name:>14s}  no moving pairs"
    o, f = s["ok"], s["flagged_raw"]
    okp = (f"{o['median']*100:5.1f} {o['p90']*100:5.1f} {o['max']*100:5.1f} {o['under_5']*100:4.0f} "
           f"{o['under_10']*100:4.0f}") if o.get("n") else "    -     -     -    -    -"
    flp = f"{f['median']*100:5.1f} {f['p90']*100:5.1f}" if f.get("n") else "    -     -"
    return (f"{name:>14s} {s['pairs']:4d} {s['flagged']*100:5.0f}%  {okp}   {flp}  {s['median_abs_z']:5.2f}  "
            + " ".join(f"{k}:{v}" for k, v in sorted(s["status"].items())))


HEADER = (f"{'input':>14s} {'pair':>4s} {'flag':>6s}  {'med':>5s} {'p90':>5s} {'max':>5s} {'<5%':>4s} "
          f"{'<10%':>4s}   {'fmed':>5s} {'fp90':>5s}  {'|z|':>5s}  statuses   (|error| %, ok pairs; f: flagged, raw)")


def bend_report(results: dict, limit_deg: float = 1.0) -> int:
    """Synthetic worlds: the |error| of each input on pairs whose true road (the ground-truth
    depth's fit) bends by more / less than ``limit_deg`` between its near and far halves, over
    the pairs not flagged and over all pairs (the flagged ones at their raw scale)."""
    import numpy as np

    print(f"pairs by the true road bend (> {limit_deg} deg: not planar), |error| median / p90 %")
    print(f"{'input':>16s} {'bend':>6s} {'pairs':>5s} {'flagged':>7s} {'ok med':>6s} {'ok p90':>6s} "
          f"{'all med':>7s} {'all p90':>7s}")
    for inp in INPUTS:
        rows = {"planar": [], "bent": []}
        for clip, res in results.items():
            if not clip.startswith("synth_") or inp not in res.get("pairs", {}):
                continue
            bend = {r["k"]: r.get("gt_bend_deg", np.nan) for r in res["pairs"]["depth"]}
            for r in res["pairs"][inp]:
                b = bend.get(r["k"], np.nan)
                if r["t_true"] > 0.2 and np.isfinite(b):
                    rows["bent" if b > limit_deg else "planar"].append((r["ok"], abs(r["err"])))
        for key, v in rows.items():
            if not v:
                continue
            ok = np.array([a for a, _ in v])
            e = np.array([b for _, b in v])

            def q(x, p):
                x = x[np.isfinite(x)]
                return f"{np.percentile(x, p) * 100:6.1f}" if len(x) else "     -"
            print(f"{inp:>16s} {key:>6s} {len(v):5d} {100 * (1 - ok.mean()):6.0f}% {q(e[ok], 50)} {q(e[ok], 90)} "
                  f" {q(e, 50)}  {q(e, 90)}")
    return 0


def sgbm_plane_clip(seq, cfg, pitches) -> dict:
    """Per frame: the SGBM road plane (pitch rad, height m, bend deg, status); per moving pair
    (|t_true| > 0.2 m): the road homography's s / |t_true| with the true motion along the prior
    pitch, each of ``pitches`` and the SGBM plane's normal of frame k."""
    import numpy as np

    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.frontend.flow import make_flow_estimator, to_grey
    from hybrid_vo.geometry.pnp import estimate_relative_pose
    from hybrid_vo.odometry.config import DepthConfig
    from hybrid_vo.road import (RoadStream, angle_deg, essential_motion, fit_road_homography,
                                         fit_road_plane, normal_from_pitch, pitch_of, points_from_depth)
    from hybrid_vo.geometry.se3 import relative_poses, rotation_angle

    intr = seq.intrinsics
    road = RoadStream(intr, cfg)   # the learned depth's road, tracked as the pipeline tracks it
    region = road.region
    dcfg = DepthConfig()   # the learned depth as the pipeline runs it (its range cap), never a fallback
    sgbm = DepthSource(seq, "sgbm")
    learned = DepthSource(seq, "learned", dcfg.weights, "none", dcfg.learned_max_depth)
    free = dataclasses.replace(cfg, max_bend_deg=90.0)
    frames, pairs, sgbm_depths = [], [], []
    for i in range(len(seq)):
        img = seq.image(i)
        sgbm_depths.append(sgbm(i, img))
        X, _ = points_from_depth(sgbm_depths[i], intr, region, cfg.dense_stride)
        pl = fit_road_plane(X, None, free)
        road.depth_cue(learned(i, img), seq.moving_mask(i))
        frames.append({"i": i, "pitch": pitch_of(pl.normal), "height": float(pl.height),
                       "bend_deg": float(pl.bend_deg), "status": pl.status, "normal": pl.normal.tolist(),
                       "learned_tracked_pitch": pitch_of(road.depth_tracker.normal)})
    if seq.poses is None:   # a raw drive without ground truth: the planes only
        return {"frames": frames, "pairs": pairs}
    T_rel = relative_poses(seq.poses)
    flow_est = make_flow_estimator("dis", preset="fast")
    img = seq.image(0)
    for k in range(len(seq) - 1):
        img1 = seq.image(k + 1)
        t_true = float(np.linalg.norm(T_rel[k][:3, 3]))
        if t_true > 0.2:
            R, t = essential_motion(T_rel[k])
            row = {"k": k, "t_true": t_true}
            # the stereo motion (SGBM depth + PnP) against the ground truth's
            st = estimate_relative_pose(flow_est(img, img1), sgbm_depths[k], intr, flow_bw=flow_est(img1, img),
                                        grey_k=to_grey(img), grey_k1=to_grey(img1))
            if st.ok and np.linalg.norm(st.T_rel[:3, 3]) > 1e-6:
                ts, tg = st.T_rel[:3, 3], T_rel[k][:3, 3]
                row["stereo_len_ratio"] = float(np.linalg.norm(ts) / t_true)
                row["stereo_dir_deg"] = angle_deg(ts / np.linalg.norm(ts), tg / t_true)
                row["stereo_rot_deg"] = float(np.degrees(rotation_angle(T_rel[k][:3, :3].T @ st.T_rel[:3, :3])))
                row["stereo_dir"], row["true_dir"] = (ts / np.linalg.norm(ts)).tolist(), (tg / t_true).tolist()
            normals = {"prior": None}
            if frames[k]["status"] == "ok":   # SGBM's own plane of frame k, where it has one
                normals["sgbm"] = np.asarray(frames[k]["normal"])
            normals.update({f"pitch {p:+.3f}": normal_from_pitch(p) for p in pitches})
            for name, n in normals.items():
                plane = fit_road_homography(img, img1, R, t, intr, region, n, cfg)
                # a flagged fit (occluded, ambiguous, not planar) gives no ratio
                row[name] = cfg.camera_height_m / plane.height / t_true if plane.ok else float("nan")
            pairs.append(row)
        img = img1
    return {"frames": frames, "pairs": pairs}


def sgbm_plane_report(args, over) -> int:
    """The ``--sgbm-plane`` mode: print and save the SGBM road planes of the real clips."""
    import numpy as np

    from hybrid_vo.config import from_dict
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.geometry.camera import backproject
    from hybrid_vo.road import DATASET_DEFAULTS, RoadConfig, normal_from_pitch

    pitches = [float(x) for x in args.pitches.split(",") if x]
    results = {}
    for q in [c for c in args.clips.split(",") if c]:
        if q == "raw":   # the KITTI raw drive: the same rig, no ground truth
            seq = open_sequence(RAW_DRIVE, root=args.raw_root, camera=0, frames=(0, 108), size=(320, 96))
        else:
            cam, fr = CLIPS[q]
            seq = open_sequence(q, root=args.kitti, camera=cam, frames=fr, size=(320, 96))
        h, pitch = DATASET_DEFAULTS[seq.source]
        cfg = from_dict(RoadConfig, {"camera_height_m": h, "pitch_rad": pitch, **over})
        if not results:   # the nearest road the image sees: the lowest row's ray on the prior plane
            intr = seq.intrinsics
            ray = backproject(np.ones(1), intr, np.array([[intr.cx, intr.height - 1.0]]))[0]
            ahead = cfg.camera_height_m / float(ray @ normal_from_pitch(cfg.pitch_rad)) * ray[2]
            print(f"lowest image row meets the prior road plane ({cfg.camera_height_m} m, pitch "
                  f"{cfg.pitch_rad} rad) {ahead:.1f} m ahead")
        r = sgbm_plane_clip(seq, cfg, pitches)
        results[q] = r
        fr_ok = [f for f in r["frames"] if f["status"] == "ok"]
        print(f"\nkitti {q}: {len(seq)} frames; SGBM road plane in {len(fr_ok)}", end="")
        if fr_ok:
            pit = [f["pitch"] for f in fr_ok]
            hs = [f["height"] for f in fr_ok]
            bends = [f["bend_deg"] for f in fr_ok if np.isfinite(f["bend_deg"])]
            print(f": pitch median {np.median(pit):+.3f} rad ({min(pit):+.3f}..{max(pit):+.3f}), height "
                  f"{min(hs):.2f}-{max(hs):.2f} m (camera height {cfg.camera_height_m} m), bend "
                  + (f"{min(bends):.1f}-{max(bends):.1f} deg" if bends else "-"), end="")
        print(f"; the learned depth's tracked road pitch median "
              f"{np.median([f['learned_tracked_pitch'] for f in r['frames']]):+.3f} rad")
        st = [p for p in r["pairs"] if "stereo_dir_deg" in p]
        if st:
            med = {f: float(np.median([p[f] for p in st])) for f in ("stereo_len_ratio", "stereo_dir_deg",
                                                                      "stereo_rot_deg")}
            print(f"  stereo motion (SGBM + PnP) against the ground truth over {len(st)} pairs: length ratio median "
                  f"{med['stereo_len_ratio']:.3f}, direction {med['stereo_dir_deg']:.2f} deg "
                  f"(max {max(p['stereo_dir_deg'] for p in st):.2f}), rotation {med['stereo_rot_deg']:.3f} deg; "
                  f"direction y median: stereo {np.median([p['stereo_dir'][1] for p in st]):+.3f}, "
                  f"truth {np.median([p['true_dir'][1] for p in st]):+.3f}")
        names = dict.fromkeys(n for p in r["pairs"] for n in p if n in ("prior", "sgbm") or n.startswith("pitch "))
        for n in names:
            v = np.array([p.get(n, np.nan) for p in r["pairs"]], float)
            print(f"  homography with the true motion, normal {n:>13s}: s / |t_true| median {np.nanmedian(v):.3f} "
                  f"over {int(np.isfinite(v).sum())} of {len(v)} moving pairs")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sgbm_plane.json").write_text(json.dumps(results, indent=1))
    print(f"\nwrote {out / 'sgbm_plane.json'}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kitti", default=KITTI, help="KITTI odometry root ('' to skip the real clips)")
    ap.add_argument("--clips", default=",".join(CLIPS), help="real clips to run")
    ap.add_argument("--synthetic", default="", help="synthetic worlds, e.g. 00,02,08 (training only)")
    ap.add_argument("--frames", type=int, default=100, help="frames per synthetic world")
    ap.add_argument("--seed", type=int, default=0, help="synthetic world seed (50: worlds no shipped network saw)")
    ap.add_argument("--set", action="append", default=[], help="RoadConfig override key=value")
    ap.add_argument("--set-tv", action="append", default=[],
                    help="RoadConfig override of the two-view inputs only, key=value")
    ap.add_argument("--out", default="runs/diag_road")
    ap.add_argument("--bend-report", default="",
                    help="print the error split by the true road bend from an earlier OUT/diag_road.json")
    ap.add_argument("--sgbm-plane", action="store_true",
                    help="the road plane of the real clips' SGBM stereo depth, and the homography along it")
    ap.add_argument("--raw-root", default=str(shared_data_dir() / "kitti_raw"),
                    help="--sgbm-plane: KITTI raw root for the clip name 'raw' (%(default)s)")
    ap.add_argument("--pitches", default="-0.035,-0.03,-0.02,-0.01,0",
                    help="--sgbm-plane: fixed road pitches (rad) to run the homography along")
    args = ap.parse_args(argv)
    if args.bend_report:
        return bend_report(json.loads(Path(args.bend_report).read_text()))

    import numpy as np
    import yaml

    from hybrid_vo.config import from_dict
    from hybrid_vo.datasets.factory import open_sequence, open_synthetic_sequence
    from hybrid_vo.road import DATASET_DEFAULTS, RoadConfig

    def parse(kvs):
        return {kv.split("=", 1)[0]: yaml.safe_load(kv.split("=", 1)[1]) for kv in kvs}

    over, over_tv = parse(args.set), parse(args.set_tv)
    if args.sgbm_plane:
        return sgbm_plane_report(args, over)
    results: dict = {}
    jobs = []
    if args.kitti:
        for q in [c for c in args.clips.split(",") if c]:
            cam, fr = CLIPS[q]
            jobs.append((f"kitti_{q}", lambda q=q, cam=cam, fr=fr: open_sequence(q, root=args.kitti, camera=cam,
                                                                               frames=fr, size=(320, 96))))
    for q in [c for c in args.synthetic.split(",") if c]:
        if q in ("03", "04", "05", "06", "07", "10"):
            raise SystemExit(f"synthetic world {q} is a test world: not for tuning")
        jobs.append((f"synth_{q}", lambda q=q: open_synthetic_sequence(q, frames=(0, args.frames), size=(320, 96),
                                                                        seed=args.seed, reason=None)))
    pooled: dict = {k: [] for k in INPUTS + ("pnp",)}
    for name, opener in jobs:
        seq = opener()
        h, pitch = DATASET_DEFAULTS[seq.source]
        cfg = from_dict(RoadConfig, {"camera_height_m": h, "pitch_rad": pitch, **over})
        cfg_tv = from_dict(RoadConfig, {**dataclasses.asdict(cfg), **over_tv})
        recs = run_clip(seq, cfg, cfg_tv)
        results[name] = {"config": dataclasses.asdict(cfg), "config_two_view": dataclasses.asdict(cfg_tv),
                         "pairs": recs,
                         "summary": {k: summarise(v) for k, v in recs.items() if v}}
        print(f"\n{name} ({len(seq)} frames, camera {seq.camera}, h {cfg.camera_height_m} m, "
              f"pitch {cfg.pitch_rad} rad)\n{HEADER}")
        for k, v in recs.items():
            if v:
                print(fmt(k, results[name]["summary"][k]))
                pooled[k] += [dict(r, clip=name) for r in v]
        pit = [r["pitch"] for r in recs["depth"] if r["ok"]]
        if pit:
            print(f"{'':>14s} tracked pitch (depth input) last {pit[-1]:+.4f} rad, median {np.median(pit):+.4f}")
    for group, pref in (("kitti", "kitti_"), ("synthetic", "synth_")):
        recs = {k: [r for r in v if r["clip"].startswith(pref)] for k, v in pooled.items()}
        if any(recs.values()):
            print(f"\npooled {group}\n{HEADER}")
            results[f"pooled_{group}"] = {k: summarise(v) for k, v in recs.items() if v}
            for k, s in results[f"pooled_{group}"].items():
                print(fmt(k, s))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "diag_road.json").write_text(json.dumps(results, indent=1))
    print(f"\nwrote {out / 'diag_road.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
