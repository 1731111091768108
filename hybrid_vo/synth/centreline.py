"""The camera path resampled into a road centreline (every ``SAMPLE_STEP_M``) with a frame
(forward, right, down) and a signed curvature per sample."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M, arc_length


SAMPLE_STEP_M = 1.0


DOWN = np.array([0.0, 1.0, 0.0])


@dataclass
class Centreline:
    """The camera path resampled every SAMPLE_STEP_M: s (M,), points c (M,3) (camera height),
    unit forward f, right r and down d (M,3), signed curvature kappa (M,) (+ = turning right)."""

    s: np.ndarray
    c: np.ndarray
    f: np.ndarray
    r: np.ndarray
    d: np.ndarray
    kappa: np.ndarray

    def frame_at(self, s_query: float, lateral: float, height_above_road: float = 0.0):
        """Pose (4x4, x right, y down, z forward) on the road surface at arc length s_query,
        lateral offset ``lateral`` (+ right), raised by height_above_road."""
        i = np.clip(np.interp(s_query, self.s, np.arange(len(self.s))), 0, len(self.s) - 1)
        i0 = int(np.floor(i))
        i1 = min(i0 + 1, len(self.s) - 1)
        w = i - i0
        c = (1 - w) * self.c[i0] + w * self.c[i1]
        f = (1 - w) * self.f[i0] + w * self.f[i1]
        d = (1 - w) * self.d[i0] + w * self.d[i1]
        f /= np.linalg.norm(f)
        d = d - f * (d @ f)
        d /= np.linalg.norm(d)
        r = np.cross(d, f)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = r, d, f
        T[:3, 3] = c + lateral * r + (CAMERA_HEIGHT_M - height_above_road) * d
        return T


def make_centreline(positions: np.ndarray) -> Centreline:
    """Resample camera positions (N,3) by arc length into a smooth centreline."""
    from scipy.ndimage import gaussian_filter1d

    p = np.asarray(positions, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-4])
    p = p[keep]
    cum = arc_length(p)
    total = cum[-1]
    if total < 2.0:  # (nearly) standing still: a short straight street along the view
        p = np.array([p[0], p[0] + [0, 0, 2.0]])
        cum = np.array([0.0, 2.0])
        total = 2.0
    # extend 60 m before the start and after the end so the street continues in view
    ext = 60.0
    d0 = p[min(1, len(p) - 1)] - p[0]
    d1 = p[-1] - p[max(len(p) - 2, 0)]
    d0 /= max(np.linalg.norm(d0), 1e-9)
    d1 /= max(np.linalg.norm(d1), 1e-9)
    s = np.arange(-ext, total + ext + 1e-9, SAMPLE_STEP_M)
    c = np.stack([np.interp(s, cum, p[:, j]) for j in range(3)], 1)
    before, after = s < 0, s > total
    c[before] = p[0] + np.outer(s[before], d0)
    c[after] = p[-1] + np.outer(s[after] - total, d1)
    c_s = gaussian_filter1d(c, 2.0, axis=0, mode="nearest")
    f = np.gradient(c_s, axis=0)
    f = gaussian_filter1d(f, 2.0, axis=0, mode="nearest")
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    d = DOWN - f * (f @ DOWN)[:, None]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.cross(d, f)
    heading = np.unwrap(np.arctan2(f[:, 0], f[:, 2]))
    kappa = gaussian_filter1d(np.gradient(heading, s), 2.0, mode="nearest")
    return Centreline(s=s, c=c, f=f, r=r, d=d, kappa=kappa)
