"""KITTI-like camera trajectories (pure maths, no I/O).

A generated trajectory imitates a car driving through a town at 10 Hz: straight streets and
gentle bends at 5-14 m/s, 90-degree turns at junctions at 4-7 m/s, full stops of 1-6 s, gentle
hills, and small pitch/roll vibration of the car body. Speed is planned with acceleration
limits (forward/backward pass over arc length), so it is smooth and physically plausible.

Poses are T_world_cam0 (4x4) in KITTI's convention: camera x right, y down, z forward; the
world is the first camera (the first pose is the identity) and the ground lies ~1.65 m below
the camera (+y).

Every generated trajectory is a prefix of one drive per (sequence id, seed), WORLD_FRAMES long:
``generate_trajectory(seq, n, seed)`` is its first n frames, whatever n, so a short clip and a
long one of the same sequence share their first frames exactly.
"""
from __future__ import annotations

import functools
import zlib

import numpy as np

from hybrid_vo.geometry.se3 import invert, rot_x, rot_y, rot_z, so3_exp

FRAME_RATE_HZ = 10.0
CAMERA_HEIGHT_M = 1.65
MAX_SPEED_MPS = 15.0
ACCEL_MPS2 = 1.5
DECEL_MPS2 = 2.5
_DS = 0.1  # arc-length step of the planner (m)
WORLD_FRAMES = 5000  # frames of every generated drive: 500 s, more than KITTI's longest sequence (19: 4981)


def sequence_rng(seq: str, seed: int, salt: str = "") -> np.random.Generator:
    """A numpy Generator determined by (sequence id, seed, salt), stable across runs/machines."""
    key = zlib.crc32(f"{seq}|{salt}".encode()) & 0xFFFFFFFF
    return np.random.default_rng([key, int(seed) & 0xFFFFFFFF])


def default_length(seq: str) -> int | None:
    """Default frame count of a generated trajectory for KITTI ids 00-21 (500-1200 frames,
    fixed per id, independent of the seed); None for other ids (the caller must say)."""
    if not (len(seq) == 2 and seq.isdigit() and int(seq) <= 21):
        return None
    rng = sequence_rng(seq, 0, "length")
    return int(rng.integers(5, 13)) * 100


def _smooth(x: np.ndarray, sigma_samples: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, sigma_samples, mode="nearest")


def _plan_segments(rng: np.random.Generator, min_length_m: float):
    """Piecewise plan over arc length: lists of (length, curvature, speed limit) and stop
    arc-lengths with dwell times."""
    lengths, curv, vmax, stops = [], [], [], []
    total = 0.0
    cruise = rng.uniform(8.0, 13.0)
    # start from standstill with a short straight
    while total < min_length_m:
        r = rng.random()
        if r < 0.55:  # straight street or gentle bend
            L = rng.uniform(40.0, 250.0)
            k = 0.0 if rng.random() < 0.6 else rng.choice([-1, 1]) / rng.uniform(150.0, 600.0)
            v = min(MAX_SPEED_MPS - 0.5, cruise + rng.uniform(-3.0, 2.5))
        elif r < 0.85:  # junction turn
            R = rng.uniform(9.0, 22.0)
            ang = np.deg2rad(rng.uniform(70.0, 100.0))
            L = R * ang
            k = rng.choice([-1, 1]) / R
            v = min(7.0, np.sqrt(2.0 * R))  # ~2 m/s^2 lateral acceleration
        else:  # stop (traffic light, give way) after a short approach
            L = rng.uniform(15.0, 40.0)
            k = 0.0
            v = min(MAX_SPEED_MPS - 0.5, cruise)
            stops.append((total + L, rng.uniform(1.0, 6.0)))
        lengths.append(L)
        curv.append(k)
        vmax.append(v)
        total += L
    return np.array(lengths), np.array(curv), np.array(vmax), stops


def generate_trajectory(seq: str, n_frames: int, seed: int = 0) -> np.ndarray:
    """(n_frames, 4, 4) KITTI-like T_world_cam0 poses: the first n_frames of the drive of
    (seq, seed) (see :func:`drive`), 1 <= n_frames <= WORLD_FRAMES."""
    if n_frames < 1:
        raise ValueError("n_frames must be >= 1")
    if n_frames > WORLD_FRAMES:
        raise ValueError(f"a generated drive has {WORLD_FRAMES} frames, {n_frames} were asked for")
    return drive(seq, seed)[:int(n_frames)].copy()


def drive(seq: str, seed: int = 0) -> np.ndarray:
    """(WORLD_FRAMES, 4, 4) T_world_cam0 poses of the one generated drive of (seq, seed),
    deterministic; the first pose is the identity. Read-only (cached): copy before changing."""
    return _drive(str(seq), int(seed))


@functools.lru_cache(maxsize=4)
def _drive(seq: str, seed: int) -> np.ndarray:
    rng = sequence_rng(seq, seed, "trajectory")
    # Enough road for the worst case (average speed >= ~3 m/s) plus look-ahead.
    need_m = WORLD_FRAMES / FRAME_RATE_HZ * MAX_SPEED_MPS * 0.6 + 200.0
    while True:
        lengths, curv, vmax, stops = _plan_segments(rng, need_m)
        poses = _simulate(rng, lengths, curv, vmax, stops, WORLD_FRAMES)
        if poses is not None:
            poses.setflags(write=False)
            return poses
        need_m *= 2.0


def arc_length(positions: np.ndarray) -> np.ndarray:
    """(N,) m: the cumulative length of the path through positions (N,3), 0 at the first."""
    p = np.asarray(positions, float)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def revisit_pairs(poses: np.ndarray, radius_m: float = 8.0, min_gap_m: float = 60.0) -> np.ndarray:
    """(P, 2) index pairs (i < j) of poses (N,4,4) where the path passes a place again: camera
    positions within ``radius_m`` in plan view (x, z; y is down) and more than ``min_gap_m``
    apart along the path, so the two passes share the road under them."""
    from scipy.spatial import cKDTree

    p = np.asarray(poses, float)[:, :3, 3]
    s = arc_length(p)
    pairs = cKDTree(p[:, [0, 2]]).query_pairs(radius_m, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64)
    pairs = np.sort(pairs, axis=1)
    return pairs[np.abs(s[pairs[:, 1]] - s[pairs[:, 0]]) > min_gap_m]


def _path_heading_slope(p: np.ndarray, half_m: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit plan-view heading (N,2) (x, z) and slope (N,) (dy per metre of plan distance, y down)
    of the path p (N,3), over +-half_m of path (frame differences are noise where the car
    stands); (0, 0) and 0 where the path does not move over that span."""
    s = arc_length(p)
    s = s + 1e-9 * np.arange(len(s))  # strictly increasing through stops
    ahead = np.stack([np.interp(s + half_m, s, p[:, d]) for d in range(3)], 1)
    behind = np.stack([np.interp(s - half_m, s, p[:, d]) for d in range(3)], 1)
    tangent = ahead - behind
    th = np.linalg.norm(tangent[:, [0, 2]], axis=1)
    moving = th > 1e-3
    slope = np.where(moving, tangent[:, 1] / np.where(moving, th, 1.0), 0.0)
    heading = np.where(moving[:, None], tangent[:, [0, 2]] / np.where(moving, th, 1.0)[:, None], 0.0)
    return heading, slope


def rig_pitch(poses: np.ndarray) -> float:
    """The camera's pitch over the road under it (rad, VISO2's convention: negative = nose
    down), the median over the poses (N,4,4) T_world_cam0 that move of the angle between the
    camera's forward axis and the path's slope, the road a world lays along the path being
    level across and along the path. 0 for a generated drive (its camera follows the road's
    slope, up to vibration); about -0.017 along KITTI's ground truth (its rig looks down)."""
    P = np.asarray(poses, float)
    heading, slope = _path_heading_slope(P[:, :3, 3])
    moving = np.linalg.norm(heading, axis=1) > 0
    if not moving.any():
        return 0.0
    fwd = P[moving, :3, 2]
    down_of_view = np.arctan2(fwd[:, 1], np.linalg.norm(fwd[:, [0, 2]], axis=1))
    down_of_path = np.arctan(slope[moving])
    return float(-np.median(down_of_view - down_of_path))


def revisit_gaps(poses: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(P,) m: for each revisit pair (i, j) how far the road of pass j at pose i's place lies
    below pose i's (y down): y_j plus j's path slope times i's offset along j's heading, minus
    y_i. The road is level across, so the lateral offset does not enter. 0 when the passes share
    one surface."""
    p = np.asarray(poses, float)[:, :3, 3]
    i, j = pairs[:, 0], pairs[:, 1]
    heading, slope = _path_heading_slope(p)
    along = np.einsum("ij,ij->i", p[i][:, [0, 2]] - p[j][:, [0, 2]], heading[j])
    return p[j, 1] + along * slope[j] - p[i, 1]


def level_revisits(poses: np.ndarray, radius_m: float = 8.0, min_gap_m: float = 60.0,
                   knot_step_m: float = 20.0, smoothness: float = 10.0, tol_m: float = 0.05) -> np.ndarray:
    """Poses (N,4,4) T_world_cam0 whose heights agree wherever the path passes a place again
    (:func:`revisit_pairs`), for laying one road surface under every pass.

    Real trajectories drift in height between visits (KITTI's ground-truth poses differ by a
    median 0.4 m at 00's revisits and 1.6-3.2 m at 02's, 08's and 09's), and a world built
    along them puts the other pass's road above or below this one's. The correction c(s) (m,
    along y, the world's down) is piecewise linear in arc length (knots every ``knot_step_m``),
    0 at the start, and minimises the mean squared height gap over the revisit pairs plus
    ``smoothness`` times the mean squared change of slope between knots; each pose is pitched
    by the slope of c about its horizontal right axis, so the camera keeps its attitude to the
    road. The first pose and the first segment stay as they are; poses without a revisit gap
    above ``tol_m`` come back unchanged."""
    poses = np.array(poses, dtype=float)
    pairs = revisit_pairs(poses, radius_m, min_gap_m)
    gaps = revisit_gaps(poses, pairs) if len(pairs) else np.zeros(0)  # wanted c_i - c_j
    if len(pairs) == 0 or np.abs(gaps).max() <= tol_m:
        return poses
    corr, slope = _height_correction(arc_length(poses[:, :3, 3]), pairs, gaps, knot_step_m, smoothness)
    return _lift_and_pitch(poses, corr, slope)


def _height_correction(s: np.ndarray, pairs: np.ndarray, gaps: np.ndarray, knot_step_m: float,
                       smoothness: float) -> tuple[np.ndarray, np.ndarray]:
    """The correction c (N,) m along y at the arc lengths ``s`` (piecewise linear, knots every
    ``knot_step_m``, 0 and level over the first segment) that best closes the revisit ``gaps``
    (P,) of ``pairs`` (P, 2) with a ``smoothness``-weighted bending penalty (sparse least
    squares), and its continuous slope (N,)."""
    from scipy.sparse import coo_matrix, vstack
    from scipy.sparse.linalg import lsqr

    knots = np.arange(0.0, s[-1] + knot_step_m, knot_step_m)
    K = len(knots)
    # c(s_k) = (1 - w) a_m + w a_{m+1}: the interpolation rows of every pose
    m = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, K - 2)
    w = (s - knots[m]) / knot_step_m

    def interp_rows(idx):
        n = len(idx)
        r = np.repeat(np.arange(n), 2)
        c = np.stack([m[idx], m[idx] + 1], 1).ravel()
        v = np.stack([1.0 - w[idx], w[idx]], 1).ravel()
        return coo_matrix((v, (r, c)), shape=(n, K)).tocsr()

    i, j = pairs[:, 0], pairs[:, 1]
    P = len(pairs)
    gap = (interp_rows(i) - interp_rows(j)) / np.sqrt(P)
    rhs_gap = gaps / np.sqrt(P)
    r = np.repeat(np.arange(K - 2), 3)
    c = (np.arange(K - 2)[:, None] + np.arange(3)[None, :]).ravel()
    v = np.tile([1.0, -2.0, 1.0], K - 2) * np.sqrt(smoothness / max(K - 2, 1))
    bend = coo_matrix((v, (r, c)), shape=(K - 2, K))
    # c = 0 and level over the first segment, so the first pose stays where it is
    anchor = coo_matrix(([1e3, -1e3, 1e3], ([0, 1, 1], [0, 0, 1])), shape=(2, K))
    A = vstack([gap, bend, anchor]).tocsr()
    b = np.concatenate([rhs_gap, np.zeros(K - 2), [0.0, 0.0]])
    a = lsqr(A, b, atol=1e-12, btol=1e-12, iter_lim=20 * K)[0]
    corr = (1.0 - w) * a[m] + w * a[m + 1]
    # slope of c, continuous: the segments' slopes interpolated between their midpoints
    seg_slope = np.diff(a) / knot_step_m
    return corr, np.interp(s, knots[:-1] + 0.5 * knot_step_m, seg_slope)


def _lift_and_pitch(poses: np.ndarray, corr: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """Each pose raised by corr (N,) m along y and pitched by the slope's angle about its
    horizontal right axis, so the camera keeps its attitude to the corrected road."""
    down = np.array([0.0, 1.0, 0.0])
    out = poses.copy()
    for k in range(len(poses)):
        fwd = poses[k, :3, 2]
        h = np.array([fwd[0], 0.0, fwd[2]])
        axis = np.cross(h, down)
        norm = np.linalg.norm(axis)
        if norm > 1e-9:
            out[k, :3, :3] = so3_exp(axis / norm * np.arctan(slope[k])) @ poses[k, :3, :3]
        out[k, 1, 3] = poses[k, 1, 3] + corr[k]
    return out


def _speed_and_time(s: np.ndarray, vlim: np.ndarray, stops: list, stop_idx: list):
    """The speed (m/s) at the arc lengths ``s`` under the limits ``vlim`` (forward acceleration
    and backward braking passes on v^2), the time (s) to reach each (1 s standing at the start,
    the dwell at each stop), and the (s, t) knots of the drive, a stop a repeated s at two times."""
    v2 = vlim ** 2
    for i in range(1, len(s)):
        v2[i] = min(v2[i], v2[i - 1] + 2 * ACCEL_MPS2 * _DS)
    for i in range(len(s) - 2, -1, -1):
        v2[i] = min(v2[i], v2[i + 1] + 2 * DECEL_MPS2 * _DS)
    v = np.sqrt(v2)
    dt = _DS / np.maximum(0.5 * (v[1:] + v[:-1]), 0.05)
    t = np.concatenate([[0.0], np.cumsum(dt)]) + 1.0
    for i, (_, dwell) in zip(stop_idx, stops):
        t[i + 1:] += dwell
    ks, kt = [0.0], [0.0]
    dwell_at = {i: dw for i, (_, dw) in zip(stop_idx, stops)}
    for i in range(len(s)):
        ks.append(s[i])
        kt.append(t[i])
        if i in dwell_at:
            ks.append(s[i])
            kt.append(t[i] + dwell_at[i])
    return v, t, ks, kt


def _hills(rng, s: np.ndarray) -> np.ndarray:
    """Gentle hills along the arc lengths ``s``: a sum of three low-frequency sinusoids (slope
    below about 3 %), 0 at the start."""
    hill = np.zeros_like(s)
    for _ in range(3):
        wl = rng.uniform(150.0, 600.0)
        amp = rng.uniform(0.0, 0.025) * wl / (2 * np.pi)
        hill += amp * np.sin(2 * np.pi * s / wl + rng.uniform(0, 2 * np.pi))
    return hill - hill[0]


def _simulate(rng, lengths, curv, vmax, stops, n_frames):
    total = float(lengths.sum())
    s = np.arange(0.0, total, _DS)
    seg = np.minimum(np.searchsorted(np.cumsum(lengths), s, side="right"), len(lengths) - 1)
    kappa = _smooth(curv[seg], 4.0 / _DS)  # clothoid-like transitions over ~10 m
    vlim = np.minimum(vmax[seg], np.sqrt(2.5 / np.maximum(np.abs(kappa), 1e-6)))
    vlim[0] = 0.0
    stop_idx = [min(int(round(a / _DS)), len(s) - 1) for a, _ in stops]
    for i in stop_idx:
        vlim[i] = 0.0
    v, t, ks, kt = _speed_and_time(s, vlim, stops, stop_idx)
    t_frames = np.arange(n_frames) / FRAME_RATE_HZ
    if t_frames[-1] > t[-1]:
        return None
    s_frames = np.interp(t_frames, np.asarray(kt), np.asarray(ks))

    heading = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * _DS)])
    hill = _hills(rng, s)
    fwd = np.stack([np.sin(heading), np.cos(heading)], axis=1)  # (x, z) per unit arc length
    xz = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (fwd[1:] + fwd[:-1]) * _DS, axis=0)])
    slope = np.gradient(hill, _DS)

    x = np.interp(s_frames, s, xz[:, 0])
    z = np.interp(s_frames, s, xz[:, 1])
    y = -np.interp(s_frames, s, hill)  # y is down
    yaw = np.interp(s_frames, s, heading)
    pitch = np.arctan(np.interp(s_frames, s, slope))
    # car-body vibration and suspension pitch under acceleration (a few tenths of a degree)
    speed = np.interp(s_frames, s, v)
    accel = np.gradient(speed) * FRAME_RATE_HZ
    vib = _smooth(rng.normal(size=(n_frames, 3)), 1.5) * np.array([0.0015, 0.0012, 0.004])
    pitch = pitch - 0.003 * accel + vib[:, 0] * np.minimum(speed, 1.0)
    roll = vib[:, 1] * np.minimum(speed, 1.0)
    y = y + vib[:, 2] * np.minimum(speed, 1.0)

    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    for k in range(n_frames):
        poses[k, :3, :3] = rot_y(yaw[k]) @ rot_x(pitch[k]) @ rot_z(roll[k])
        poses[k, :3, 3] = (x[k], y[k], z[k])
    return invert(poses[0]) @ poses
