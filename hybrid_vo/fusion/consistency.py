"""Covariance consistency against the fused solution: inflate a stream where it claims more
than it delivers.

After a first solve, each factor's measurement is compared with the fused relative pose of
its two frames: its NEES e^T Sigma^-1 e, e = (Log(R_fused R_meas^T), t_fused - t_meas)
(:func:`hybrid_vo.fusion.nees.relative_pose_error`). Over a sliding window of a stream's own
factors, the median NEES of a calibrated 6-dof stream is 5.35 (chi^2(6)); a stream whose
windowed median exceeds ``gate`` times that has every factor of the window's centre inflated
by median / 5.35, and the graph is solved again. The median, not the mean, so the single
gross failures that the robust kernel already handles do not inflate their neighbours.

This is a chi^2 check in the spirit of adaptive covariance scaling (dynamic covariance
scaling, Agarwal et al. ICRA 2013, scales one factor at a time; this scales a stream over a
stretch of the run, where a stream's bias is slow: the road cue on a pitching road, L-VO's
scale in a new scene). A stream that agrees with the others is never touched, and no ground
truth is read.
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.fusion.nees import nees

CHI2_6_MEDIAN = 5.348


def factor_nees(T_meas: np.ndarray, cov: np.ndarray, T_fused: np.ndarray) -> np.ndarray:
    """(M,) NEES of measured relative poses (M, 4, 4) with covariances (M, 6, 6) against the
    fused relative poses (M, 4, 4) of the same frame pairs."""
    if len(T_meas) == 0:
        return np.zeros(0)
    return nees(T_meas, cov, T_fused)


def windowed_inflation(values: np.ndarray, window: int, gate: float,
                       expected: float = CHI2_6_MEDIAN) -> np.ndarray:
    """(M,) variance multipliers (>= 1) for one stream's factors in order, from their NEES
    ``values`` (M,): the median over a centred window of ``window`` factors divided by
    ``expected``, where that ratio exceeds ``gate``; 1 elsewhere."""
    v = np.asarray(values, float)
    m = len(v)
    out = np.ones(m)
    if m == 0 or window <= 0:
        return out
    half = window // 2
    for i in range(m):
        ratio = np.median(v[max(0, i - half):min(m, i + half + 1)]) / expected
        if ratio > gate:
            out[i] = ratio
    return out


def relative_of(poses: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(M, 4, 4) relative poses inv(P_i) P_j of a trajectory (N, 4, 4) for index arrays i, j."""
    Pi, Pj = poses[np.asarray(i, int)], poses[np.asarray(j, int)]
    return np.linalg.inv(Pi) @ Pj
