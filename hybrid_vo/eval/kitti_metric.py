"""The KITTI odometry metric, computed exactly as the official devkit does
(``devkit_odometry/cpp/evaluate_odometry.cpp``).

For every 10th frame ``first`` and every length L in 100, 200, ..., 800 m:

- ``last`` is the first frame whose distance along the ground-truth path exceeds
  dist[first] + L (segments running past the end are skipped);
- pose_error = inv(inv(est[first]) @ est[last]) @ (inv(gt[first]) @ gt[last]);
- r_err = angle of its rotation, acos(clip(0.5 (trace - 1), -1, 1)), t_err = norm of its
  translation, each divided by L; speed = L / (0.1 (last - first + 1)) m/s.

t_rel = mean t_err * 100 (%), r_rel = mean r_err * 180/pi * 100 (deg/100 m), over all
segments. The devkit does this arithmetic in single precision (cumulative distances, the
trace, the norms, the sums of the mean); it is reproduced here bit for bit, because the
float32 trace quantises small rotation errors (steps of ~3.5e-4 rad) and the float32
distances decide which frame ends a segment. Matrices are inverted and multiplied in double
precision step for step as the devkit's Matrix class does (Gauss-Jordan with full pivoting),
so even round-off-sized errors (an estimate equal to the ground truth) agree. Pure maths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import accumulate, relative_poses, so3_exp, so3_log

LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)  # metres
STEP_SIZE = 10  # frames between segment starts ("every second" at 10 Hz)
SPEEDS = tuple(float(s) for s in range(2, 25, 2))  # speed bins in m/s, half-width 2
F32 = np.float32


def trajectory_distances(poses: np.ndarray) -> np.ndarray:
    """(N,) float32 cumulative path length along (N, 4, 4) poses, as the devkit sums it."""
    t = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    d = (t[:-1] - t[1:]).astype(F32)  # double difference, then float
    step = np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2])
    return np.concatenate([np.zeros(1, F32), np.cumsum(step, dtype=F32)])


def last_frame_from_segment_length(dist: np.ndarray, first: np.ndarray, length: float) -> np.ndarray:
    """For each start frame, the first frame i with dist[i] > dist[first] + length
    (float32 comparison), or -1 when the path is too short."""
    target = dist[first] + F32(length)  # float32 sum
    last = np.searchsorted(dist, target, side="right")
    return np.where(last < len(dist), last, -1)


def rotation_error(pose_error: np.ndarray) -> np.ndarray:
    """Angle (rad, float32) of (..., 4, 4) error poses, with the devkit's float arithmetic."""
    a = pose_error[..., 0, 0].astype(F32)
    b = pose_error[..., 1, 1].astype(F32)
    c = pose_error[..., 2, 2].astype(F32)
    d = (0.5 * ((a + b + c).astype(np.float64) - 1.0)).astype(F32)
    d = np.maximum(np.minimum(d, F32(1.0)), F32(-1.0))
    return np.arccos(d.astype(np.float64)).astype(F32)


def translation_error(pose_error: np.ndarray) -> np.ndarray:
    """Norm (float32) of the translation of (..., 4, 4) error poses, in float arithmetic."""
    dx = pose_error[..., 0, 3].astype(F32)
    dy = pose_error[..., 1, 3].astype(F32)
    dz = pose_error[..., 2, 3].astype(F32)
    return np.sqrt((dx * dx + dy * dy) + dz * dz)


def devkit_matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(..., 4, 4) products summed as the devkit's Matrix::operator* does (k = 0..3 in order,
    no fused multiply-add), so results match it to the last bit."""
    C = A[..., :, 0, None] * B[..., None, 0, :]
    for k in range(1, A.shape[-1]):
        C = C + A[..., :, k, None] * B[..., None, k, :]
    return C


def devkit_inv(M: np.ndarray) -> np.ndarray:
    """(..., n, n) inverses by Gauss-Jordan elimination with full pivoting, step for step as
    the devkit's Matrix::inv (libviso's Matrix::solve with B = I), in double precision."""
    A = np.array(M, dtype=np.float64, copy=True)
    batch = A.shape[:-2]
    n = A.shape[-1]
    A = A.reshape(-1, n, n)
    N = len(A)
    B = np.broadcast_to(np.eye(n), A.shape).copy()
    ipiv = np.zeros((N, n), dtype=np.int64)
    rows = np.arange(N)
    flat_order = np.arange(n * n)
    for _ in range(n):
        # the last entry (row-major scan) of maximal |A[j, k]| with ipiv[j] != 1, ipiv[k] == 0
        allowed = (ipiv[:, :, None] != 1) & (ipiv[:, None, :] == 0)
        absA = np.where(allowed, np.abs(A), -1.0).reshape(N, n * n)
        best = absA.max(axis=1, keepdims=True)
        idx = np.where(absA == best, flat_order, -1).max(axis=1)
        irow, icol = idx // n, idx % n
        ipiv[rows, icol] += 1
        swap = irow != icol
        if swap.any():
            r, a, b = rows[swap], irow[swap], icol[swap]
            A[r, a], A[r, b] = A[r, b].copy(), A[r, a].copy()
            B[r, a], B[r, b] = B[r, b].copy(), B[r, a].copy()
        pivinv = 1.0 / A[rows, icol, icol]
        A[rows, icol, icol] = 1.0
        A[rows, icol] *= pivinv[:, None]
        B[rows, icol] *= pivinv[:, None]
        dum = A[rows, :, icol].copy()  # (N, n): column icol of every row
        dum[rows, icol] = 0.0
        other = np.ones((N, n), dtype=bool)
        other[rows, icol] = False
        A[rows, :, icol] = np.where(other, 0.0, A[rows, :, icol])
        A -= np.where(other[:, :, None], A[rows, icol][:, None, :] * dum[:, :, None], 0.0)
        B -= np.where(other[:, :, None], B[rows, icol][:, None, :] * dum[:, :, None], 0.0)
    return B.reshape(batch + (n, n))


def _f32_mean(x: np.ndarray) -> np.float32:
    """Mean as the devkit computes it: a sequential float32 sum divided by float32(n)."""
    total = np.cumsum(np.asarray(x, F32), dtype=F32)[-1]
    return F32(total / F32(len(x)))


def _t_percent(mean_t: np.float32) -> float:
    return float(F32(mean_t * F32(100)))


def _r_deg_per_100m(mean_r: np.float32) -> float:
    return float(np.float64(F32(mean_r * F32(180))) / np.pi * 100.0)


@dataclass(frozen=True)
class KittiErrors:
    """Per-segment errors of one or more runs and their devkit averages.

    t_rel: mean translation error in %, r_rel: mean rotation error in deg/100 m (None when
    no segment was scored, i.e. the run is shorter than 100 m). Arrays (segments,):
    first_frame, last_frame, length (m), t_err (m/m), r_err (rad/m), speed (m/s); sequence
    tells which run each segment comes from when several were pooled.
    """

    t_rel: float | None
    r_rel: float | None
    segments: int
    first_frame: np.ndarray
    last_frame: np.ndarray
    length: np.ndarray
    t_err: np.ndarray
    r_err: np.ndarray
    speed: np.ndarray
    sequence: np.ndarray

    def by_length(self) -> list[tuple[float, float, float, int]]:
        """[(length m, t_rel %, r_rel deg/100 m, n)] per segment length, the devkit's
        path-length error plot (bins |len - L| < 1, at least 3 segments)."""
        out = []
        for L in LENGTHS:
            sel = np.abs(self.length - F32(L)) < 1.0
            if sel.sum() > 2.5:
                out.append((L, _t_percent(_f32_mean(self.t_err[sel])),
                            _r_deg_per_100m(_f32_mean(self.r_err[sel])), int(sel.sum())))
        return out

    def by_speed(self) -> list[tuple[float, float, float, int]]:
        """[(speed m/s, t_rel %, r_rel deg/100 m, n)] per speed bin 2, 4, ..., 24 m/s, the
        devkit's speed error plot (bins |speed - s| < 2, at least 3 segments)."""
        out = []
        for s in SPEEDS:
            sel = np.abs(self.speed - F32(s)) < 2.0
            if sel.sum() > 2.5:
                out.append((s, _t_percent(_f32_mean(self.t_err[sel])),
                            _r_deg_per_100m(_f32_mean(self.r_err[sel])), int(sel.sum())))
        return out

    def to_dict(self) -> dict:
        return {"t_rel": self.t_rel, "r_rel": self.r_rel, "segments": self.segments}


def _from_segments(first, last, length, t_err, r_err, speed, sequence) -> KittiErrors:
    n = len(first)
    t_rel = _t_percent(_f32_mean(t_err)) if n else None
    r_rel = _r_deg_per_100m(_f32_mean(r_err)) if n else None
    return KittiErrors(t_rel, r_rel, n, first, last, length, t_err, r_err, speed, sequence)


def _check(poses: np.ndarray, what: str) -> np.ndarray:
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] not in ((4, 4), (3, 4)):
        raise InputError(f"{what} poses must have shape (N, 4, 4), got {P.shape}")
    if P.shape[1] == 3:
        P = np.concatenate([P, np.tile([[[0.0, 0.0, 0.0, 1.0]]], (len(P), 1, 1))], axis=1)
    if not np.all(np.isfinite(P)):
        raise InputError(f"{what} poses hold NaN or infinite values")
    return P


def kitti_odometry_errors(gt: np.ndarray, est: np.ndarray, sequence: str = "") -> KittiErrors:
    """The devkit's errors of one run: gt and est (N, 4, 4) poses of the same N frames
    (frame k of est is frame k of gt; the frame rate is taken as 10 Hz, as in KITTI)."""
    gt = _check(gt, "ground-truth")
    est = _check(est, "estimated")
    if len(gt) != len(est):
        raise InputError(f"the estimate has {len(est)} poses but the ground truth has {len(gt)}")
    if len(gt) == 0:
        raise InputError("no poses to evaluate")
    dist = trajectory_distances(gt)
    starts = np.arange(0, len(gt), STEP_SIZE)
    # segment order as the devkit: for each start frame, lengths ascending
    firsts, lasts, lens = [], [], []
    last_by_len = np.stack([last_frame_from_segment_length(dist, starts, L) for L in LENGTHS], axis=1)
    for k, f in enumerate(starts):
        for j, L in enumerate(LENGTHS):
            if last_by_len[k, j] != -1:
                firsts.append(f)
                lasts.append(last_by_len[k, j])
                lens.append(L)
    first = np.array(firsts, dtype=np.int64)
    last = np.array(lasts, dtype=np.int64)
    length = np.array(lens, dtype=F32)
    seq = np.full(len(first), sequence, dtype=object)
    if len(first) == 0:
        e = np.zeros(0, F32)
        return _from_segments(first, last, length, e, e, e, seq)
    mul, inv = devkit_matmul, devkit_inv
    delta_gt = mul(inv(gt[first]), gt[last])
    delta_est = mul(inv(est[first]), est[last])
    pose_error = mul(inv(delta_est), delta_gt)
    r_err = rotation_error(pose_error) / length
    t_err = translation_error(pose_error) / length
    num_frames = (last - first + 1).astype(F32)
    speed = (length.astype(np.float64) / (0.1 * num_frames.astype(np.float64))).astype(F32)
    return _from_segments(first, last, length, t_err, r_err, speed, seq)


def pool(errors: list[KittiErrors]) -> KittiErrors:
    """All segments of several runs together, in the given order: the devkit's statistics
    over a set of sequences (its stats.txt)."""
    cat = lambda name: np.concatenate([getattr(e, name) for e in errors]) if errors else np.zeros(0)
    return _from_segments(cat("first_frame"), cat("last_frame"), cat("length").astype(F32),
                          cat("t_err").astype(F32), cat("r_err").astype(F32), cat("speed").astype(F32),
                          cat("sequence"))


@dataclass(frozen=True)
class SequenceSetErrors:
    """Errors over several sequences.

    per_sequence: {name: KittiErrors}; pooled: all segments together (the devkit's stats);
    t_rel_mean / r_rel_mean: the mean of the per-sequence values over the sequences that
    have segments (how papers' tables average), None when none has.
    """

    per_sequence: dict[str, KittiErrors]
    pooled: KittiErrors
    t_rel_mean: float | None
    r_rel_mean: float | None

    def to_dict(self) -> dict:
        return {"per_sequence": {k: v.to_dict() for k, v in self.per_sequence.items()},
                "pooled": self.pooled.to_dict(),
                "mean_of_sequences": {"t_rel": self.t_rel_mean, "r_rel": self.r_rel_mean}}


def evaluate_sequences(runs: dict[str, tuple[np.ndarray, np.ndarray]]) -> SequenceSetErrors:
    """{name: (gt, est)} -> per-sequence, pooled and mean-of-sequences errors."""
    per = {name: kitti_odometry_errors(gt, est, sequence=name) for name, (gt, est) in runs.items()}
    scored = [e for e in per.values() if e.segments]
    t_mean = float(np.mean([e.t_rel for e in scored])) if scored else None
    r_mean = float(np.mean([e.r_rel for e in scored])) if scored else None
    return SequenceSetErrors(per, pool(list(per.values())), t_mean, r_mean)


def length_heading_split(gt: np.ndarray, est: np.ndarray) -> dict:
    """How much of a run's t_rel is the length of its steps and how much their heading.

    gt, est: (N, 4, 4) poses. Returns t_rel (%), r_rel (deg/100 m), ``length_ratio`` (estimated
    over true path length) and t_rel after three repairs from the ground truth:
    ``t_rel_true_lengths`` (every step at its true length, direction and rotation kept),
    ``t_rel_one_scale`` (all steps times true / estimated path length) and
    ``t_rel_true_rotations`` (every step with its true rotation, translation kept). t_rel
    values are None for runs shorter than the shortest segment. ``pitch_drift`` is the mean
    pitch error (rotation about the camera's x axis, deg) per 100 moving pairs (true step over
    5 cm), and ``r_rel_no_pitch_drift`` the r_rel with that one constant taken off every moving
    pair: how much of r_rel is a steady pitch drift (None where r_rel is).
    """
    gt, est = _check(gt, "gt"), _check(est, "est")
    if gt.shape != est.shape:
        raise InputError(f"{len(est)} estimated poses against {len(gt)} ground-truth poses")
    re, rg = relative_poses(est), relative_poses(gt)
    le, lg = np.linalg.norm(re[:, :3, 3], axis=1), np.linalg.norm(rg[:, :3, 3], axis=1)
    ratio = float(le.sum() / max(lg.sum(), 1e-12))

    def t_rel(rel: np.ndarray) -> float | None:
        return kitti_odometry_errors(gt, accumulate(rel, gt[0])).t_rel

    true_len, one, true_rot = re.copy(), re.copy(), re.copy()
    true_len[:, :3, 3] *= (lg / np.maximum(le, 1e-12))[:, None]
    one[:, :3, 3] /= max(ratio, 1e-12)
    true_rot[:, :3, :3] = rg[:, :3, :3]
    moving = lg > 0.05
    pitch = np.array([so3_log(a[:3, :3].T @ b[:3, :3])[0] for a, b in zip(rg[moving], re[moving])])
    drift = float(pitch.mean()) if len(pitch) else 0.0                          # rad per pair
    no_drift = re.copy()
    no_drift[moving, :3, :3] = so3_exp(np.array([-drift, 0.0, 0.0])) @ re[moving, :3, :3]
    e = kitti_odometry_errors(gt, est)
    return {"t_rel": e.t_rel, "r_rel": e.r_rel, "length_ratio": ratio,
            "t_rel_true_lengths": t_rel(true_len), "t_rel_one_scale": t_rel(one),
            "t_rel_true_rotations": t_rel(true_rot), "pitch_drift": float(np.degrees(drift) * 100),
            "r_rel_no_pitch_drift": kitti_odometry_errors(gt, accumulate(no_drift, gt[0])).r_rel}
