"""Sanity checks of rendered synthetic frames.

A world is laid along its camera path, but the terrain under every place takes its height
from the nearest road sample in plan view (:func:`hybrid_vo.synth.street.terrain`). Where a
drive comes back to a place at another height (a generated drive's height wanders; a loop in
a trajectory with height drift), the other pass's terrain and road rise through this one: on
the generated drive of 02 (seed 0) the camera sinks from 1.65 m to 0.02 m above the surface
under it over frames 190-290. Frames like that are no road scene, and tools that learn or
measure on the worlds should check :func:`camera_clearance`.
"""
from __future__ import annotations

import numpy as np


def camera_clearance(depth: np.ndarray, intr, rows: int = 16, half_width: int = 50) -> float:
    """The camera's distance (m) from the plane of the surface seen ahead at the bottom of the
    image: a least-squares plane through the back-projected ground-truth depth (H, W) m (0
    invalid) of the bottom ``rows`` rows and the ``2 half_width`` central columns, so the
    camera's pitch and roll do not enter. NaN with fewer than 20 valid pixels. On a road it
    is the camera height (1.65 m in the synthetic worlds); a car close ahead reads less."""
    z = np.asarray(depth, dtype=np.float64)
    H, W = z.shape
    c = int(round(intr.cx))
    u0, u1 = max(0, c - half_width), min(W, c + half_width)
    patch = z[H - rows:, u0:u1]
    ok = np.isfinite(patch) & (patch > 0)
    if ok.sum() < 20:
        return float("nan")
    v, u = np.mgrid[H - rows:H, u0:u1].astype(np.float64)
    Z = patch[ok]
    P = np.stack([(u[ok] - intr.cx) * Z / intr.fx, (v[ok] - intr.cy) * Z / intr.fy, Z], 1)
    m = P.mean(0)
    n = np.linalg.svd(P - m, full_matrices=False)[2][-1]
    return float(abs(n @ m))
