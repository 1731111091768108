"""Online alignment of a biased relative-pose stream to a reference stream.

A learned regressor (L-VO) carries slowly varying biases that its per-pair covariance cannot
express: its metric scale and a small rotation offset depend on how far the scene is from its
training data (on the synthetic worlds L-VO's translation reads 0.75-1.03 of the truth while
the depth-based PnP stream reads 0.92-1.04). Those errors are correlated over time, so a pose
graph that treats them as independent per-pair noise integrates them into drift.

:class:`OnlineAlignment` (one pair at a time, online) and :func:`align_to_reference` (a whole
stream, built on it) estimate the bias of the source stream against a reference stream (the
PnP stream, metric through the learned depth) over a sliding window of *earlier* pairs where
both succeeded (causal, so the same numbers come out online and in batch) and remove it: translation times the median length ratio |t_ref| / |t_src|, rotation pre-multiplied by
Exp of the median rotation offset Log(R_ref R_src^T). The source then brings what it has and
the reference lacks, its pair-to-pair noise being independent, while the drift-prone
low-frequency part comes from the reference alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.fusion.nees import relative_pose_error
from hybrid_vo.geometry.se3 import so3_exp


@dataclass(frozen=True)
class Alignment:
    """Per-pair corrections applied by :func:`align_to_reference`.

    scale: (M,) translation multipliers (1 where too few earlier pairs); rotation: (M, 3)
    axis-angle offsets (rad) pre-multiplied onto the source rotations; support: (M,) number
    of earlier pairs each estimate used.
    """

    scale: np.ndarray
    rotation: np.ndarray
    support: np.ndarray


def pair_bias(T_src: np.ndarray, ok_src: np.ndarray, T_ref: np.ndarray, ok_ref: np.ndarray,
              min_translation: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair bias of the source against the reference: (ratio (M,) = |t_ref| / |t_src|,
    offset (M, 3) = Log(R_ref R_src^T) in rad, the rotation part of
    :func:`~hybrid_vo.fusion.nees.relative_pose_error`), NaN where either stream failed (and,
    for the ratio, where either translation is below ``min_translation`` metres)."""
    T_src = np.asarray(T_src, float)
    T_ref = np.asarray(T_ref, float)
    if T_ref.shape != T_src.shape or T_src.ndim != 3 or T_src.shape[1:] != (4, 4):
        raise ValueError(f"pair_bias: T_src {T_src.shape} and T_ref {T_ref.shape} must both "
                         "be (M, 4, 4)")
    M = len(T_src)
    both = np.asarray(ok_src, bool)[:M] & np.asarray(ok_ref, bool)[:M]
    t_src = np.linalg.norm(T_src[:, :3, 3], axis=1)
    t_ref = np.linalg.norm(T_ref[:, :3, 3], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(both & (t_src > min_translation) & (t_ref > min_translation),
                         t_ref / t_src, np.nan)
    offset = np.full((M, 3), np.nan)
    idx = np.flatnonzero(both)
    offset[idx] = relative_pose_error(T_src[idx], T_ref[idx])[:, :3]
    return ratio, offset


def correction_at(ratio: np.ndarray, offset: np.ndarray, k: int, window: int = 50,
                  min_pairs: int = 5, translation: bool = True, rotation: bool = True
                  ) -> tuple[float, np.ndarray, int]:
    """Bias correction of pair k from the earlier pairs max(0, k - window) .. k - 1 of
    :func:`pair_bias`'s arrays: (scale, rotation offset (3,), number of pairs used). Each is
    the identity (1, zeros) with fewer than ``min_pairs`` usable pairs."""
    if window < 1 or min_pairs < 1:
        raise ValueError("correction_at: window and min_pairs must be >= 1")
    lo = max(0, k - window)
    s, w, used = 1.0, np.zeros(3), 0
    if translation:
        r = ratio[lo:k]
        r = r[np.isfinite(r)]
        used = len(r)
        if len(r) >= min_pairs:
            s = float(np.median(r))
    if rotation:
        o = offset[lo:k]
        o = o[np.all(np.isfinite(o), axis=1)]
        used = max(used, len(o))
        if len(o) >= min_pairs:
            w = np.median(o, axis=0)
    return s, w, used


def apply_correction(T: np.ndarray, cov: np.ndarray | None, scale: float, offset: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """One relative pose (4, 4) and its covariance (6, 6, rotation first, first-camera
    frame, or None) corrected: R <- Exp(offset) R, t <- scale t. The translation block of the
    covariance scales by scale^2 (cross terms by scale); a fixed rotation offset leaves a
    first-frame rotation error as it is."""
    out = np.array(T, float)
    out[:3, :3] = so3_exp(offset) @ out[:3, :3]
    out[:3, 3] = scale * out[:3, 3]
    if cov is None:
        return out, None
    d = np.r_[1.0, 1.0, 1.0, scale, scale, scale]
    return out, np.asarray(cov, float) * d[:, None] * d[None, :]


class OnlineAlignment:
    """Causal bias alignment of a source stream to a reference, one pair at a time.

    Pair k is corrected (:meth:`correct`) from the pairs recorded before it (:meth:`record`,
    :meth:`record_all`): the medians of :func:`correction_at` over the previous ``window``
    pairs where both streams succeeded. Each pair's bias is computed once when it is recorded.
    """

    def __init__(self, n_pairs: int, window: int = 50, min_pairs: int = 5,
                 translation: bool = True, rotation: bool = True, min_translation: float = 0.1):
        if window < 1 or min_pairs < 1:
            raise ValueError("OnlineAlignment: window and min_pairs must be >= 1")
        self.window, self.min_pairs = int(window), int(min_pairs)
        self.translation, self.rotation = translation, rotation
        self.min_translation = min_translation
        self.ratio = np.full(n_pairs, np.nan)
        self.offset = np.full((n_pairs, 3), np.nan)

    def record_all(self, T_src: np.ndarray, ok_src: np.ndarray, T_ref: np.ndarray,
                   ok_ref: np.ndarray) -> None:
        """Record pairs 0..M-1 at once ((M, 4, 4) poses, (M,) flags)."""
        M = len(T_src)
        self.ratio[:M], self.offset[:M] = pair_bias(T_src, ok_src, T_ref, ok_ref,
                                                    self.min_translation)

    def record(self, k: int, T_src: np.ndarray, ok_src: bool, T_ref: np.ndarray,
               ok_ref: bool) -> None:
        """Record pair k's bias ((4, 4) poses of both streams, their ok flags)."""
        r, o = pair_bias(np.asarray(T_src)[None], [ok_src], np.asarray(T_ref)[None], [ok_ref],
                         self.min_translation)
        self.ratio[k], self.offset[k] = r[0], o[0]

    def correct(self, k: int, T: np.ndarray, cov: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray | None, tuple[float, np.ndarray, int]]:
        """Source pair k (4, 4) and its covariance corrected from the earlier recorded pairs
        -> (T, cov, (scale, rotation offset, pairs used))."""
        c = correction_at(self.ratio, self.offset, k, self.window, self.min_pairs,
                          self.translation, self.rotation)
        T2, cov2 = apply_correction(T, cov, c[0], c[1])
        return T2, cov2, c


def align_to_reference(T_src: np.ndarray, ok_src: np.ndarray, T_ref: np.ndarray,
                       ok_ref: np.ndarray, cov_src: np.ndarray | None = None, *,
                       window: int = 50, min_pairs: int = 5, translation: bool = True,
                       rotation: bool = True, min_translation: float = 0.1
                       ) -> tuple[np.ndarray, np.ndarray | None, Alignment]:
    """Remove the windowed bias of a source stream relative to a reference stream.

    T_src, T_ref: (M, 4, 4) relative poses of the same pairs (T_rel = inv(T_k) T_k+1);
    ok_src, ok_ref: (M,) bool; cov_src: (M, 6, 6) source covariances (rotation first, frame
    of the first camera) or None. Pair k gets :meth:`OnlineAlignment.correct` from the
    earlier pairs, exactly as online. Returns (T aligned, cov aligned or None,
    :class:`Alignment`).
    """
    M = len(T_src)
    al = OnlineAlignment(M, window, min_pairs, translation, rotation, min_translation)
    al.record_all(T_src, ok_src, T_ref, ok_ref)
    T_out = np.array(T_src, float)
    cov_out = None if cov_src is None else np.array(cov_src, float)
    scale, rot, support = np.ones(M), np.zeros((M, 3)), np.zeros(M, int)
    for k in range(M):
        T_out[k], c, (scale[k], rot[k], support[k]) = al.correct(
            k, T_out[k], None if cov_out is None else cov_out[k])
        if cov_out is not None:
            cov_out[k] = c
    return T_out, cov_out, Alignment(scale, rot, support)


def road_log_ratios(road_length: np.ndarray, T_pnp: np.ndarray, ok_pnp: np.ndarray,
                    min_translation: float = 0.1) -> np.ndarray:
    """(M,) log(road_length / |t_pnp|) per pair: the road homography's length (``road_length``
    (M,) m, NaN where it measured none) against PnP's (T_pnp (M, 4, 4)); NaN where either is
    missing, PnP failed or a length is below ``min_translation`` m."""
    M = len(T_pnp)
    road = np.asarray(road_length, float)[:M]
    t = np.linalg.norm(np.asarray(T_pnp, float)[:, :3, 3], axis=1)
    use = np.asarray(ok_pnp, bool)[:M] & (np.nan_to_num(road) > min_translation) & (t > min_translation)
    out = np.full(M, np.nan)
    out[use] = np.log(road[use] / t[use])
    return out


def road_anchor_at(log_ratios: np.ndarray, k: int, window: int, gate: float, min_pairs: int) -> float:
    """PnP's translation multiplier for pair k: exp(r) with r the median of ``log_ratios``
    (:func:`road_log_ratios`) over the earlier pairs [k - window, k) that have one, where
    |r| > ``gate`` and at least ``min_pairs`` pairs gave it; 1 otherwise (and for window 0)."""
    if window <= 0:
        return 1.0
    v = log_ratios[max(0, k - window):k]
    v = v[np.isfinite(v)]
    if len(v) < min_pairs:
        return 1.0
    r = float(np.median(v))
    return float(np.exp(r)) if abs(r) > gate else 1.0


def road_anchor_scales(road_length: np.ndarray, T_pnp: np.ndarray, ok_pnp: np.ndarray, window: int,
                       gate: float, min_pairs: int, min_translation: float = 0.1) -> np.ndarray:
    """(M,) translation multipliers of the depth-based stream (PnP) from the camera-height cue
    (:func:`road_anchor_at` for every pair; causal, so online and batch agree).

    The road cue is exact geometry (the camera height) but noisy pair to pair; a depth network
    out of its domain is biased for long stretches: the median over a window keeps the second
    and not the first, and the gate keeps the depth wherever the two agree to within its
    in-domain spread.
    """
    lr = road_log_ratios(road_length, T_pnp, ok_pnp, min_translation)
    return np.array([road_anchor_at(lr, k, window, gate, min_pairs) for k in range(len(lr))])


def scale_translation(T: np.ndarray, cov: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """A relative pose (4, 4) with its translation times ``s`` and its (6, 6) covariance
    (rotation first) carried along: translation rows and columns times ``s``."""
    T = T.copy()
    T[:3, 3] *= s
    J = np.diag([1.0, 1.0, 1.0, s, s, s])
    return T, J @ cov @ J
