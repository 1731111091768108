"""Where the road is: the image region where the prior road plane lies ahead, and the road
points lifted from the learned depth or triangulated from two views.

The region is scale free: pixels whose ray meets the plane of the prior normal inside the box
|x| < lateral_ratio h, min_depth_ratio h < z < depth_ratio h (h the camera height in any unit),
split into a grid of cells for the coverage test of the fits.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject
from hybrid_vo.geometry.correspondences import select_correspondences
from hybrid_vo.geometry.two_view import triangulate
from hybrid_vo.road.config import RoadConfig
from hybrid_vo.road.normal import normal_from_pitch


def select_road_points(X: np.ndarray, normal: np.ndarray, lateral_ratio: float = 3.0,
                       depth_ratio: float = 25.0, min_depth_ratio: float = 0.0) -> np.ndarray:
    """(N,) bool: finite points X (N, 3) in front of and below the camera along ``normal``
    inside the scale-free road box |x| < lateral_ratio d, min_depth_ratio d < z < depth_ratio d
    (d = X . normal, each point's height below the camera)."""
    X = np.asarray(X, float).reshape(-1, 3)
    d = X @ np.asarray(normal, float)
    finite = np.all(np.isfinite(X), axis=1)
    with np.errstate(invalid="ignore"):
        return (finite & (X[:, 2] > 0) & (d > 0) & (np.abs(X[:, 0]) < lateral_ratio * d)
                & (X[:, 2] < depth_ratio * d) & (X[:, 2] > min_depth_ratio * d))


@dataclass(frozen=True)
class RoadRegion:
    """The image region where the prior road plane lies inside the road box.

    mask: (H, W) bool; cell: (H, W) int grid-cell id of each region pixel (-1 outside);
    n_cells: number of cells holding region pixels."""

    mask: np.ndarray
    cell: np.ndarray
    n_cells: int

    def cells_of(self, uv: np.ndarray) -> np.ndarray:
        """(N,) cell ids of pixels uv (N, 2) (rounded; -1 outside the region or the image)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        H, W = self.mask.shape
        u = np.rint(uv[:, 0]).astype(np.int64)
        v = np.rint(uv[:, 1]).astype(np.int64)
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        out = np.full(len(uv), -1, np.int64)
        out[inside] = self.cell[v[inside], u[inside]]
        return out


def road_region(intr: Intrinsics, cfg: RoadConfig, normal: np.ndarray | None = None) -> RoadRegion:
    """Pixels whose ray meets the plane ``normal`` . X = 1 (prior pitch when None) inside the
    road box of ``cfg`` (scale free: the height cancels), with a grid of ``cfg.grid`` cells
    over the region's bounding box."""
    n = normal_from_pitch(cfg.pitch_rad) if normal is None else np.asarray(normal, float)
    rays = backproject(np.ones((intr.height, intr.width)), intr)            # (H, W, 3), z = 1
    nr = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = 1.0 / nr                                                      # distance for h = 1
        mask = ((nr > 0) & (lam * np.abs(rays[..., 0]) < cfg.lateral_ratio)
                & (lam < cfg.depth_ratio) & (lam > cfg.min_depth_ratio))
    cell = np.full(mask.shape, -1, np.int64)
    if not mask.any():
        return RoadRegion(mask, cell, 0)
    vs, us = np.nonzero(mask)
    gu, gv = cfg.grid
    cu = np.minimum(((us - us.min()) * gu) // max(us.max() - us.min() + 1, 1), gu - 1)
    cv = np.minimum(((vs - vs.min()) * gv) // max(vs.max() - vs.min() + 1, 1), gv - 1)
    ids = cu + gu * cv
    # cells with only a sliver of region pixels are not counted (a corner of the trapezoid)
    counts = np.bincount(ids, minlength=gu * gv)
    big = counts >= 0.25 * counts.max()
    remap = np.full(gu * gv, -1, np.int64)
    remap[big] = np.arange(int(big.sum()))
    cell[vs, us] = remap[ids]
    return RoadRegion(mask, cell, int(big.sum()))


def points_from_depth(depth: np.ndarray, intr: Intrinsics, region: RoadRegion, stride: int = 2,
                      moving_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Road-region pixels of a depth map (H, W) (0 / NaN invalid), every ``stride`` pixels,
    lifted to camera points: (X (N, 3) in the depth's units, uv (N, 2) pixels)."""
    depth = np.asarray(depth, float)
    if depth.shape != region.mask.shape:
        raise ValueError(f"depth {depth.shape} does not match the road region {region.mask.shape}")
    keep = region.mask & np.isfinite(depth) & (depth > 0)
    if moving_mask is not None:
        keep &= ~np.asarray(moving_mask, bool)
    sub = np.zeros_like(keep)
    o = stride // 2
    sub[o::stride, o::stride] = True
    vs, us = np.nonzero(keep & sub)
    uv = np.stack([us, vs], axis=-1).astype(float)
    return backproject(depth[vs, us], intr, uv), uv


def points_from_two_view(uv_k: np.ndarray, uv_k1: np.ndarray, R: np.ndarray, t_unit: np.ndarray,
                         intr: Intrinsics, region: RoadRegion | None = None,
                         min_parallax_deg: float = 0.05
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate matches uv_k -> uv_k1 ((N, 2) px) with the essential motion X_1 = R X_0 + t
    (|t| = 1, :func:`hybrid_vo.geometry.two_view.essential_step`), keeping points in front of
    both cameras with at least ``min_parallax_deg`` parallax (and in ``region`` when given).

    Returns (X (M, 3) in units of |t|, uv (M, 2) pixels of frame k, weights (M,)): the weight
    is the parallax squared (normalised to mean 1), since a road point's height error from
    triangulation goes as 1 / parallax."""
    uv_k = np.asarray(uv_k, float).reshape(-1, 2)
    uv_k1 = np.asarray(uv_k1, float).reshape(-1, 2)
    t = np.asarray(t_unit, float).reshape(3)
    t = t / np.linalg.norm(t)
    if region is not None and len(uv_k):
        inr = region.cells_of(uv_k) >= 0
        uv_k, uv_k1 = uv_k[inr], uv_k1[inr]
    if len(uv_k) == 0:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0)
    X, par = triangulate(uv_k, uv_k1, intr.K, R, t)
    X1 = X @ np.asarray(R, float).T + t
    ok = np.all(np.isfinite(X), axis=1) & (X[:, 2] > 0) & (X1[:, 2] > 0) & (par >= min_parallax_deg)
    w = par[ok] ** 2
    w = w / w.mean() if len(w) else w
    return X[ok], uv_k[ok], np.clip(w, 0.05, 20.0)


def dense_road_matches(flow: np.ndarray, region: RoadRegion, flow_bw: np.ndarray | None = None,
                       stride: int = 2, fb_thresh: float = 1.0,
                       moving_mask: np.ndarray | None = None):
    """Every ``stride``-th road-region pixel with its flow target, forward-backward checked
    (:func:`hybrid_vo.geometry.correspondences.select_correspondences` with the region as its
    valid set): a :class:`~hybrid_vo.geometry.correspondences.Correspondences`."""
    fake_depth = np.where(region.mask, 10.0, 0.0).astype(np.float32)
    return select_correspondences(flow, fake_depth, flow_bw=flow_bw, moving_mask=moving_mask,
                                  grid=(1, 1), per_cell=10**9, fb_thresh=fb_thresh, min_depth=1.0,
                                  max_depth=60.0, stride=stride)
