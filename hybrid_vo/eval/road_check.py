"""The road that stereo sees, as a check of the road-plane scale cue (``hybrid-vo eval road``).

The road stream (:mod:`hybrid_vo.road`) assumes a camera height and a prior pitch, and tracks the
road plane on the learned depth. Stereo is exact where a user has it, so per frame this fits the
road plane (:func:`~hybrid_vo.road.fit_road_plane`, no bend limit) to SGBM stereo depth over the
road region: its pitch, its height below the camera and its near/far bend, beside the pitch the
road stream tracks on the learned depth. Per moving pair (|t_true| > 0.2 m, clips with poses) it
runs the road homography with the true motion and reads the length ratio s / |t_true| along the
prior pitch, a sweep of fixed pitches and SGBM's own plane, and checks the stereo motion (SGBM
depth + PnP) against the recorded poses in length, direction and rotation: a check of the clip's
poses as much as of the cue.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from hybrid_vo.frontend.flow import make_flow_estimator, to_grey
from hybrid_vo.geometry.camera import backproject
from hybrid_vo.geometry.se3 import relative_poses, rotation_angle

MOVING_M = 0.2   # pairs shorter than this (m) say nothing about scale


def road_planes(seq, cfg, weights=None) -> tuple[list[dict], list[np.ndarray]]:
    """Per frame: SGBM's road plane (pitch rad, height m, bend deg, status, normal) and the road
    stream's tracked pitch on the learned depth -> (records, SGBM depths (H, W) m)."""
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.odometry.config import DepthConfig
    from hybrid_vo.road import RoadStream, fit_road_plane, pitch_of, points_from_depth

    intr = seq.intrinsics
    road = RoadStream(intr, cfg)   # the learned depth's road, tracked as the pipeline tracks it
    dcfg = DepthConfig()           # the learned depth as the pipeline runs it (its range cap), no fallback
    sgbm = DepthSource(seq, "sgbm")
    learned = DepthSource(seq, "learned", weights or dcfg.weights, "none", dcfg.learned_max_depth)
    free = dataclasses.replace(cfg, max_bend_deg=90.0)
    frames, depths = [], []
    for i in range(len(seq)):
        img = seq.image(i)
        depths.append(sgbm(i, img))
        X, _ = points_from_depth(depths[i], intr, road.region, cfg.dense_stride)
        pl = fit_road_plane(X, None, free)
        road.depth_cue(learned(i, img), seq.moving_mask(i))
        frames.append({"i": i, "pitch": pitch_of(pl.normal), "height": float(pl.height),
                       "bend_deg": float(pl.bend_deg), "status": pl.status, "normal": pl.normal.tolist(),
                       "learned_tracked_pitch": pitch_of(road.depth_tracker.normal)})
    return frames, depths


def stereo_motion_check(T_true: np.ndarray, T_stereo: np.ndarray) -> dict:
    """The stereo motion (4, 4) against the true one (4, 4): length ratio, direction and rotation
    differences (deg) and both unit directions."""
    from hybrid_vo.road import angle_deg

    ts, tg = T_stereo[:3, 3], T_true[:3, 3]
    ds, dg = ts / np.linalg.norm(ts), tg / np.linalg.norm(tg)
    return {"stereo_len_ratio": float(np.linalg.norm(ts) / np.linalg.norm(tg)),
            "stereo_dir_deg": angle_deg(ds, dg),
            "stereo_rot_deg": float(np.degrees(rotation_angle(T_true[:3, :3].T @ T_stereo[:3, :3]))),
            "stereo_dir": ds.tolist(), "true_dir": dg.tolist()}


def homography_length_ratios(seq, cfg, frames: list[dict], depths: list[np.ndarray], pitches) -> list[dict]:
    """Per moving pair k -> k+1: the road homography's s / |t_true| with the true motion along
    each normal (prior pitch, ``pitches`` rad, SGBM's plane of frame k where it has one; NaN
    where the fit is flagged) and :func:`stereo_motion_check`."""
    from hybrid_vo.geometry.pnp import estimate_relative_pose
    from hybrid_vo.road import essential_motion, fit_road_homography, normal_from_pitch, road_region

    intr, region = seq.intrinsics, road_region(seq.intrinsics, cfg)
    T_rel, flow = relative_poses(seq.poses), make_flow_estimator("dis", preset="fast")
    pairs, img = [], seq.image(0)
    for k in range(len(seq) - 1):
        img1 = seq.image(k + 1)
        t_true = float(np.linalg.norm(T_rel[k][:3, 3]))
        if t_true > MOVING_M:
            row = {"k": k, "t_true": t_true}
            st = estimate_relative_pose(flow(img, img1), depths[k], intr, flow_bw=flow(img1, img),
                                        grey_k=to_grey(img), grey_k1=to_grey(img1))
            if st.ok and np.linalg.norm(st.T_rel[:3, 3]) > 1e-6:
                row.update(stereo_motion_check(T_rel[k], st.T_rel))
            normals = {"prior": None}
            if frames[k]["status"] == "ok":
                normals["sgbm"] = np.asarray(frames[k]["normal"])
            normals.update({f"pitch {p:+.3f}": normal_from_pitch(p) for p in pitches})
            R, t = essential_motion(T_rel[k])
            for name, n in normals.items():
                plane = fit_road_homography(img, img1, R, t, intr, region, n, cfg)
                row[name] = cfg.camera_height_m / plane.height / t_true if plane.ok else float("nan")
            pairs.append(row)
        img = img1
    return pairs


def check_road(seq, cfg, pitches=(), weights=None) -> dict:
    """{"frames": :func:`road_planes` records, "pairs": :func:`homography_length_ratios` (empty
    without poses)} of one sequence; ``cfg`` a RoadConfig with the height and pitch set."""
    frames, depths = road_planes(seq, cfg, weights)
    pairs = [] if seq.poses is None else homography_length_ratios(seq, cfg, frames, depths, pitches)
    return {"frames": frames, "pairs": pairs}


def road_ahead_m(intr, cfg) -> float:
    """How far ahead (m, along the optical axis) the lowest image row meets the prior road plane."""
    from hybrid_vo.road import normal_from_pitch

    ray = backproject(np.ones(1), intr, np.array([[intr.cx, intr.height - 1.0]]))[0]
    return float(cfg.camera_height_m / float(ray @ normal_from_pitch(cfg.pitch_rad)) * ray[2])


def format_road_check(name: str, r: dict, cfg) -> str:
    """The printed summary of one clip's :func:`check_road`."""
    ok = [f for f in r["frames"] if f["status"] == "ok"]
    line = f"{name}: {len(r['frames'])} frames; SGBM road plane in {len(ok)}"
    if ok:
        pit, hs = [f["pitch"] for f in ok], [f["height"] for f in ok]
        bends = [f["bend_deg"] for f in ok if np.isfinite(f["bend_deg"])]
        line += (f": pitch median {np.median(pit):+.3f} rad ({min(pit):+.3f}..{max(pit):+.3f}), height "
                 f"{min(hs):.2f}-{max(hs):.2f} m (camera height {cfg.camera_height_m} m), bend "
                 + (f"{min(bends):.1f}-{max(bends):.1f} deg" if bends else "-"))
    lines = [line + f"; the learned depth's tracked road pitch median "
             f"{np.median([f['learned_tracked_pitch'] for f in r['frames']]):+.3f} rad"]
    st = [p for p in r["pairs"] if "stereo_dir_deg" in p]
    if st:
        med = {f: float(np.median([p[f] for p in st])) for f in ("stereo_len_ratio", "stereo_dir_deg", "stereo_rot_deg")}
        lines.append(f"  stereo motion (SGBM + PnP) against the poses over {len(st)} pairs: length ratio median "
                     f"{med['stereo_len_ratio']:.3f}, direction {med['stereo_dir_deg']:.2f} deg (max "
                     f"{max(p['stereo_dir_deg'] for p in st):.2f}), rotation {med['stereo_rot_deg']:.3f} deg")
    names = dict.fromkeys(n for p in r["pairs"] for n in p if n in ("prior", "sgbm") or n.startswith("pitch "))
    for n in names:
        v = np.array([p.get(n, np.nan) for p in r["pairs"]], float)
        med = f"{np.nanmedian(v):.3f}" if np.isfinite(v).any() else "-"
        lines.append(f"  road homography with the true motion, normal {n:>13s}: s / |t_true| median {med} over "
                     f"{int(np.isfinite(v).sum())} of {len(v)} moving pairs")
    return "\n".join(lines)
