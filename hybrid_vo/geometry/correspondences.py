"""Choosing 3D-2D correspondences from dense flow and depth (pure numpy/OpenCV maths, no I/O).

From the flow k->k+1 and the metric depth of frame k, pick a spatially spread set of the most
consistent flow vectors: the image is cut into a grid of cells and, in each cell, the pixels
with the smallest consistency error are kept (forward-backward error when the backward flow is
given, else the deviation from the local median flow). Pixels on moving objects, with invalid,
too near or too far depth (sky) or whose target leaves the image are never chosen.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hybrid_vo.geometry.camera import backproject, project


@dataclass(frozen=True)
class Correspondences:
    """N chosen pixels of frame k and where the flow moves them in frame k+1.

    uv_k: (N, 2) float64 pixels (u, v) in frame k; uv_k1: (N, 2) in frame k+1;
    depth: (N,) metric z-depth of frame k at uv_k (m); score: (N,) consistency error (px,
    smaller is better); cells: number of grid cells that contributed at least one pixel.
    """

    uv_k: np.ndarray
    uv_k1: np.ndarray
    depth: np.ndarray
    score: np.ndarray
    cells: int

    def __len__(self) -> int:
        return len(self.depth)


#: Width of the 2-D maps :func:`sample_bilinear` folds point lists into. cv2.remap refuses
#: maps (and images) with a side of SHRT_MAX = 32767 or more, so a 1 x N map of N points
#: fails once N > 32766 (every candidate of a 1241x376 image at stride 2: 116 560 points).
REMAP_COLS = 4096
_REMAP_MAX_ROWS = 32766


def sample_bilinear(field: np.ndarray, x: np.ndarray, y: np.ndarray, *,
                    border: int = cv2.BORDER_REPLICATE, border_value: float = 0.0) -> np.ndarray:
    """Bilinear samples of ``field`` (H, W[, C]) at N points: (N, C) float32 (C = 1 for 2-D).

    x, y: (N,) pixel coordinates (u along the width, v along the height; pixel centres at
    integers). Points outside the image follow ``border`` (cv2 border mode; BORDER_CONSTANT
    uses ``border_value``). This is cv2.remap (INTER_LINEAR: coordinates quantised to 1/32 px)
    with the points folded into maps of at most REMAP_COLS columns, chunked if the rows would
    exceed remap's limit, so any N works. The image itself must be under 32767 px a side.
    """
    f = np.asarray(field, dtype=np.float32)
    if f.ndim not in (2, 3) or max(f.shape[:2]) >= 32767 or (f.ndim == 3 and f.shape[2] > 4):
        raise ValueError(f"sample_bilinear: field must be (H, W[, C<=4]) with sides < 32767, got {f.shape}")
    x = np.asarray(x, dtype=np.float32).ravel()
    y = np.asarray(y, dtype=np.float32).ravel()
    if x.shape != y.shape:
        raise ValueError(f"sample_bilinear: x {x.shape} and y {y.shape} differ")
    C = 1 if f.ndim == 2 else f.shape[2]
    n = x.size
    out = np.empty((n, C), np.float32)
    if n == 0:
        return out
    f = np.ascontiguousarray(f)
    cols = min(n, REMAP_COLS)
    chunk = cols * _REMAP_MAX_ROWS
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        m = b - a
        rows = -(-m // cols)
        mx = np.zeros(rows * cols, np.float32)
        my = np.zeros(rows * cols, np.float32)
        mx[:m], my[:m] = x[a:b], y[a:b]
        s = cv2.remap(f, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR,
                      borderMode=border, borderValue=(border_value,) * 4)
        out[a:b] = s.reshape(rows * cols, C)[:m]
    return out


def forward_backward_error(flow_fw: np.ndarray, flow_bw: np.ndarray) -> np.ndarray:
    """(H, W) forward-backward error |F_fw(p) + F_bw(p + F_fw(p))| in pixels
    (inf where the forward target leaves the image)."""
    H, W = flow_fw.shape[:2]
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    map_x = u + flow_fw[..., 0].astype(np.float32)
    map_y = v + flow_fw[..., 1].astype(np.float32)
    bw = cv2.remap(flow_bw.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR,
                   borderMode=cv2.BORDER_CONSTANT, borderValue=(np.nan, np.nan))
    err = np.linalg.norm(flow_fw + bw, axis=-1)
    inside = (map_x >= 0) & (map_x <= W - 1) & (map_y >= 0) & (map_y <= H - 1)
    return np.where(inside & np.isfinite(err), err, np.inf).astype(np.float32)


def local_flow_inconsistency(flow: np.ndarray, ksize: int = 5) -> np.ndarray:
    """(H, W) distance in pixels between each flow vector and its ksize x ksize median."""
    f = np.ascontiguousarray(flow.astype(np.float32))
    med = np.stack([cv2.medianBlur(np.ascontiguousarray(f[..., c]), ksize) for c in range(2)],
                   axis=-1)
    return np.linalg.norm(f - med, axis=-1)


def select_correspondences(flow: np.ndarray, depth: np.ndarray, *, flow_bw: np.ndarray | None = None,
                           moving_mask: np.ndarray | None = None, grid: tuple[int, int] = (16, 6),
                           per_cell: int = 6, fb_thresh: float = 1.0, fb_rel: float = 0.05,
                           min_depth: float = 1.0, max_depth: float = 60.0, border_px: float = 1.0,
                           stride: int = 2, keep_no_depth: bool = False) -> Correspondences:
    """Grid-spread, consistency-ranked correspondences for PnP.

    flow: (H, W, 2) flow k->k+1 in px; depth: (H, W) metric depth of frame k (0/NaN invalid);
    flow_bw: optional (H, W, 2) flow k+1->k for the forward-backward check: a pixel is kept when
    |fw + bw(x + fw)| < fb_thresh + fb_rel (|fw| + |bw|), the test of
    :func:`hybrid_vo.frontend.flow.forward_backward_mask`, evaluated here at the candidates
    only; moving_mask: optional (H, W) bool, True = moving; grid: (cells along u, cells along
    v); per_cell: pixels kept per cell; stride: candidates every ``stride`` pixels;
    keep_no_depth: also keep pixels without usable depth (invalid or beyond ``max_depth``; their
    depth is NaN in the result), for solvers that need depth only for the scale (the essential
    mode: far points pin the rotation). Pixels nearer than ``min_depth`` are dropped either way.
    """
    flow = np.asarray(flow, dtype=np.float32)
    depth = np.asarray(depth, dtype=np.float32)
    H, W = depth.shape
    if flow.shape != (H, W, 2):
        raise ValueError(f"flow {flow.shape} does not match depth {depth.shape}")
    if flow_bw is not None and np.shape(flow_bw) != (H, W, 2):
        raise ValueError(f"flow_bw {np.shape(flow_bw)} does not match flow {flow.shape}")
    o = stride // 2
    vv, uu = np.mgrid[o:H:stride, o:W:stride]
    u, v = uu.ravel().astype(np.float32), vv.ravel().astype(np.float32)
    fw = flow[vv, uu].reshape(-1, 2)
    d = depth[vv, uu].ravel()
    u1, v1 = u + fw[:, 0], v + fw[:, 1]
    has_depth = np.isfinite(d) & (d > min_depth) & (d < max_depth)
    if keep_no_depth:
        too_near = np.isfinite(d) & (d > 0) & (d <= min_depth)
        valid = ~too_near & np.isfinite(u1) & np.isfinite(v1)
        d = np.where(has_depth, d, np.nan).astype(np.float32)
    else:
        valid = has_depth & np.isfinite(u1) & np.isfinite(v1)
    valid &= (u1 >= border_px) & (u1 <= W - 1 - border_px) & (v1 >= border_px) & (v1 <= H - 1 - border_px)
    if moving_mask is not None:
        valid &= ~np.asarray(moving_mask, dtype=bool)[vv, uu].ravel()
    if flow_bw is not None:
        bw = sample_bilinear(flow_bw, np.where(valid, u1, 0), np.where(valid, v1, 0))
        score = np.linalg.norm(fw + bw, axis=1)
        valid &= score < fb_thresh + fb_rel * (np.linalg.norm(fw, axis=1) + np.linalg.norm(bw, axis=1))
    else:
        score = local_flow_inconsistency(flow)[vv, uu].ravel()
    valid &= np.isfinite(score)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        e = np.zeros((0, 2))
        return Correspondences(e, e.copy(), np.zeros(0), np.zeros(0), 0)
    keep, n_cells = _best_per_cell(u[idx], v[idx], score[idx], grid, per_cell, W, H)
    keep = idx[keep]
    uv_k = np.stack([u[keep], v[keep]], axis=-1).astype(np.float64)
    uv_k1 = np.stack([u1[keep], v1[keep]], axis=-1).astype(np.float64)
    return Correspondences(uv_k, uv_k1, d[keep].astype(np.float64), score[keep].astype(np.float64), n_cells)


def _best_per_cell(u: np.ndarray, v: np.ndarray, score: np.ndarray, grid: tuple[int, int], per_cell: int,
                   W: int, H: int) -> tuple[np.ndarray, int]:
    """(indices into u, v of the ``per_cell`` lowest-score candidates of each cell of a
    ``grid`` over the W x H image, the number of cells holding candidates)."""
    gx, gy = grid
    cell = (np.minimum((u * gx / W).astype(np.int64), gx - 1)
            + gx * np.minimum((v * gy / H).astype(np.int64), gy - 1))
    sc = score.astype(np.float64)
    order = np.argsort(cell + sc / (sc.max() + 1.0), kind="stable")  # by cell, then score
    cell_sorted = cell[order]
    first = np.r_[0, np.flatnonzero(np.diff(cell_sorted)) + 1]
    rank = np.arange(len(order)) - np.repeat(first, np.diff(np.r_[first, len(order)]))
    return order[rank < per_cell], int(len(first))


def median_flow_magnitude(flow: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Median |flow| in px over ``mask`` (all pixels when None); the stationarity test."""
    mag = np.linalg.norm(np.asarray(flow, dtype=np.float32), axis=-1)
    if mask is not None:
        mag = mag[np.asarray(mask, dtype=bool)]
    mag = mag[np.isfinite(mag)]
    return float(np.median(mag)) if mag.size else float("nan")


def refine_with_klt(corr: Correspondences, grey_k: np.ndarray, grey_k1: np.ndarray,
                    win: int = 9, levels: int = 2, fb_px: float = 0.5,
                    symmetric: bool = False) -> Correspondences:
    """Refine the flow targets of ``corr`` with pyramidal Lucas-Kanade started at the dense
    flow, keeping points whose backward track returns within ``fb_px`` pixels.

    Dense flow at low resolution (DIS at 320x96) under-estimates large motions by 10-25 %
    on KITTI; LK on the chosen pixels removes most of that bias (hybrid-vo bench pipeline).
    grey_k, grey_k1: (H, W) uint8.
    """
    if len(corr) == 0:
        return corr
    p0 = corr.uv_k.astype(np.float32).reshape(-1, 1, 2)
    p1 = corr.uv_k1.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(grey_k, grey_k1, p0, p1, winSize=(win, win), maxLevel=levels,
                                         criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(grey_k1, grey_k, p1, p0.copy(), winSize=(win, win),
                                           maxLevel=levels, criteria=crit,
                                           flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
    H, W = grey_k.shape[:2]
    q = p1.reshape(-1, 2).astype(np.float64)
    if symmetric:
        # LK's bias under patch scaling has opposite signs forward and backward: split the
        # round-trip residual between the two tracks
        q = q + 0.5 * (p0 - p0b).reshape(-1, 2)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < fb_px)
    ok &= (q[:, 0] >= 0) & (q[:, 0] <= W - 1) & (q[:, 1] >= 0) & (q[:, 1] <= H - 1)
    return Correspondences(corr.uv_k[ok], q[ok], corr.depth[ok], fb[ok].astype(np.float64), corr.cells)


def rigid_warp_jacobian(uv: np.ndarray, depth: np.ndarray, intr, T_rel: np.ndarray,
                        step_px: float = 1.0, max_dev: float = 0.5) -> np.ndarray:
    """(N, 2, 2) Jacobian d q / d p of the rigid warp p -> q = project(T_rel^-1 backproject(p,
    depth(p))) at the pixels uv (N, 2) (central differences of ``step_px``, depth sampled
    bilinearly): how a patch around p deforms between the frames (the road's patches expand and
    shear as the car drives on). T_rel: camera k+1 in camera k; depth: (H, W) metric depth of
    frame k. The identity where the depth is invalid or the Jacobian departs from it by more
    than ``max_dev`` (a depth edge inside the stencil)."""
    uv = np.asarray(uv, float)
    d = np.asarray(depth, np.float64)
    d = np.where(np.isfinite(d) & (d > 0), d, np.nan)
    Ti = np.linalg.inv(np.asarray(T_rel, float))
    J = np.empty((len(uv), 2, 2))
    for axis in (0, 1):
        e = np.zeros(2)
        e[axis] = step_px
        q = []
        for sign in (1.0, -1.0):
            p = uv + sign * e
            X = backproject(sample_bilinear(d, p[:, 0], p[:, 1])[:, 0].astype(np.float64), intr, p)
            q.append(project(X @ Ti[:3, :3].T + Ti[:3, 3], intr)[0])
        J[:, :, axis] = (q[0] - q[1]) / (2.0 * step_px)
    bad = ~np.all(np.isfinite(J), axis=(1, 2)) | (np.abs(J - np.eye(2)).max(axis=(1, 2)) > max_dev)
    J[bad] = np.eye(2)
    return J


def refine_with_warp(corr: Correspondences, grey_k: np.ndarray, grey_k1: np.ndarray,
                     jac: np.ndarray, win: int = 7, iters: int = 5,
                     max_shift_px: float = 1.0) -> Correspondences:
    """Polish the targets of ``corr`` with the patch deformation known: Gauss-Newton on the
    translation d of each target q, minimising sum_o (I_k+1(q + d + J o) - I_k(p + o) - c)^2
    over the window offsets o (c: the patch's mean brightness difference), J (N, 2, 2) the
    local warp (:func:`rigid_warp_jacobian`). OpenCV's pyramidal LK models a translation only,
    so on patches that deform (the road ahead stretches, and perspective makes its texture
    finer in a patch's upper rows, which move less) it misreads the motion by a bias that
    depends on the texture: with exact flow and depth the PnP path reads 1-3 % short on the
    synthetic worlds (docs/road.md). Points whose target moves by more than ``max_shift_px``
    are dropped. grey_k, grey_k1: (H, W) uint8."""
    if len(corr) == 0:
        return corr
    g0 = np.asarray(grey_k, np.float32)
    g1 = np.asarray(grey_k1, np.float32)
    # I_k+1 and its gradients in one 3-channel image: one remap a step samples all three
    stack = np.dstack([g1, cv2.Scharr(g1, cv2.CV_32F, 1, 0) / 32.0, cv2.Scharr(g1, cv2.CV_32F, 0, 1) / 32.0])
    r = win // 2
    o = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1)), -1).reshape(-1, 2).astype(np.float64)

    def sample(im, X):   # (N, M, 2) points -> (N, M, C) bilinear samples (1/32 px steps)
        return sample_bilinear(im, X[..., 0], X[..., 1]).reshape(X.shape[0], X.shape[1], -1)

    ref = sample(g0, np.asarray(corr.uv_k, float)[:, None, :] + o[None])[..., 0].astype(np.float64)
    ref = ref - ref.mean(axis=1, keepdims=True)
    Jo = np.matmul(o[None], np.asarray(jac, float).transpose(0, 2, 1))       # (N, M, 2): J o
    q = np.asarray(corr.uv_k1, float).copy()
    for _ in range(iters):
        S = sample(stack, q[:, None, :] + Jo).astype(np.float64)
        I1, Gx, Gy = S[..., 0], S[..., 1], S[..., 2]
        res = I1 - I1.mean(axis=1, keepdims=True) - ref
        a, b, c = (Gx * Gx).sum(1), (Gx * Gy).sum(1), (Gy * Gy).sum(1)
        bx, by = (Gx * res).sum(1), (Gy * res).sum(1)
        det = a * c - b * b
        good = np.isfinite(det) & (det > 1e-9 * np.maximum(a + c, 1e-12) ** 2)
        den = np.where(good, det, 1.0)
        d = np.stack([np.where(good, -(c * bx - b * by) / den, 0.0),
                      np.where(good, -(a * by - b * bx) / den, 0.0)], axis=1)
        d = np.clip(d, -0.5, 0.5)        # at most half a pixel a step: stay in the basin
        q += d
        if np.abs(d).max() < 0.005:      # remap samples at 1/32 px: finer steps are noise
            break
    H, W = g0.shape[:2]
    ok = (np.linalg.norm(q - corr.uv_k1, axis=1) <= max_shift_px) & np.all(np.isfinite(q), axis=1)
    # both windows inside the images (a replicated border is a texture that does not move)
    for pts in (np.asarray(corr.uv_k, float)[:, None, :] + o[None], q[:, None, :] + Jo):
        ok &= np.all((pts[..., 0] >= 0) & (pts[..., 0] <= W - 1) & (pts[..., 1] >= 0)
                     & (pts[..., 1] <= H - 1), axis=1)
    return Correspondences(corr.uv_k[ok], q[ok], corr.depth[ok], corr.score[ok], corr.cells)
