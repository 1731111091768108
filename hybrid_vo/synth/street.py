"""The street along the centreline: the world's style (lanes, parking, pavement, sun, camera
exposure), the road surfaces, kerbs, pavements, verges, the catcher ground and the terrain,
and the footprints already taken (:class:`Street`, which every step of
:func:`~hybrid_vo.synth.world.build_world` shares)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybrid_vo.synth.centreline import Centreline
from hybrid_vo.synth.mesh import GRASS, GROUND, KERB, PAVEMENT, ROAD, MeshParts


KERB_HEIGHT_M = 0.12


VERGE_FLAT_M = 8.0   # flat grass beyond the pavement, then it falls away


VERGE_SLOPE = 0.08


@dataclass
class WorldStyle:
    """Per-world appearance and layout parameters drawn from the seed."""

    lane_width: float
    n_lanes: int
    parking: float         # width of the parking strip on each side (0 = none)
    pavement_width: float
    sun_dir: np.ndarray    # unit vector towards the sun, world frame
    sun_strength: float
    ambient: float
    sky_tint: np.ndarray
    asphalt: float         # base asphalt reflectance
    exposure: float = 1.0  # camera exposure (multiplies radiance)
    crossings: np.ndarray = field(default_factory=lambda: np.zeros(0))  # zebra crossings (arc length, m)
    white_balance: np.ndarray = field(default_factory=lambda: np.ones(3))


def draw_style(rng: np.random.Generator) -> WorldStyle:
    elev = np.deg2rad(rng.uniform(20.0, 60.0))
    azim = rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(elev) * np.sin(azim), -np.sin(elev), np.cos(elev) * np.cos(azim)])
    return WorldStyle(
        lane_width=float(rng.uniform(3.0, 3.6)),
        n_lanes=int(rng.choice([2, 2, 4])),
        parking=float(rng.choice([0.0, 2.2, 2.2, 2.2])),
        pavement_width=float(rng.uniform(2.0, 4.0)),
        sun_dir=sun,
        sun_strength=float(rng.uniform(0.9, 1.3)),
        ambient=float(rng.uniform(0.12, 0.24)),
        sky_tint=np.array([rng.uniform(0.15, 0.4), rng.uniform(0.35, 0.6), rng.uniform(0.8, 1.0)]),
        asphalt=float(rng.uniform(0.12, 0.2)),
        exposure=float(rng.uniform(0.75, 1.05)),
        white_balance=rng.uniform(0.94, 1.06, size=3),
    )


def road_edges(style: WorldStyle) -> tuple[float, float]:
    """Lateral offsets (left < 0 < right) of the kerbs from the camera path (right lane)."""
    right = style.lane_width / 2 + style.parking + 0.3
    left = -(style.n_lanes - 0.5) * style.lane_width - style.parking - 0.3
    return left, right


class Occupancy:
    """Footprints already used, on a 0.5 m grid of the ground plane (x, z)."""

    def __init__(self):
        self.cells: set = set()

    @staticmethod
    def _cells(pts_xz):
        return set(map(tuple, np.floor(np.asarray(pts_xz) / 0.5).astype(np.int64).tolist()))

    def free(self, pts_xz) -> bool:
        return self.cells.isdisjoint(self._cells(pts_xz))

    def take(self, pts_xz):
        self.cells |= self._cells(pts_xz)


def footprint_points(T, sx, sz, step=0.5):
    xs = np.linspace(-sx / 2, sx / 2, max(2, int(np.ceil(sx / step)) + 1))
    zs = np.linspace(-sz / 2, sz / 2, max(2, int(np.ceil(sz / step)) + 1))
    gx, gz = np.meshgrid(xs, zs)
    local = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], 1)
    P = local @ T[:3, :3].T + T[:3, 3]
    return P[:, [0, 2]]


@dataclass
class Street:
    """What the steps of :func:`build_world` share: the centreline (M samples), the road surface
    under it gnd (M,3) m, the kerb offsets (left < 0 < right, m), the lateral extents (M,) m per
    side beyond which another part of the path is closer, the mesh being built, the 2D tree of
    the path (x, z) and the footprints already taken."""

    cl: Centreline
    style: WorldStyle
    parts: MeshParts
    tree: object
    gnd: np.ndarray
    left_edge: float
    right_edge: float
    ext_l: np.ndarray
    ext_r: np.ndarray
    occ: Occupancy = field(default_factory=Occupancy)
    district_at: object = None  # arc length (m) -> "town" | "residential" | "open"

    @property
    def M(self) -> int:
        return len(self.cl.s)

    @property
    def pw(self) -> float:
        """Pavement width (m)."""
        return self.style.pavement_width

    def edge(self, side: int) -> float:
        """Distance (m) of the kerb on ``side`` (+1 right, -1 left) from the camera path."""
        return self.right_edge if side > 0 else -self.left_edge

    def place(self, T, sx, sz, need) -> bool:
        """Take the footprint sx x sz (m, local x and z of the pose T (4,4)) when all of it is at
        least ``need`` m from the path and clear of the objects placed so far."""
        pts = footprint_points(T, sx, sz)
        d, _ = self.tree.query(pts)
        if bool(np.all(d >= need)) and self.occ.free(pts):
            self.occ.take(pts)
            return True
        return False

    def ribbon(self, l0, l1, h0, h1, mat, albedo, objrand=0.0):
        """Ribbon between lateral offsets l0 < l1 (m, arrays (M,) or scalars, clipped to the
        extents) at heights h0, h1 (m, or functions of the offset) above the road; uv is
        (lateral offset, arc length) in metres. Only the runs where it is wider than 1 mm."""
        cl, M = self.cl, self.M
        l0 = np.clip(np.broadcast_to(l0, (M,)), -self.ext_l, self.ext_r)
        l1 = np.clip(np.broadcast_to(l1, (M,)), -self.ext_l, self.ext_r)
        ok = (l1 - l0) > 1e-3
        h0 = h0(l0) if callable(h0) else h0
        h1 = h1(l1) if callable(h1) else h1
        P0 = self.gnd + l0[:, None] * cl.r - np.reshape(h0, (-1, 1)) * cl.d
        P1 = self.gnd + l1[:, None] * cl.r - np.reshape(h1, (-1, 1)) * cl.d
        UV0 = np.stack([l0, cl.s], 1)
        UV1 = np.stack([l1, cl.s], 1)
        for run in runs(ok):
            self.parts.quad_strip(P0[run], P1[run], UV0[run], UV1[run], mat, albedo, objrand)


def runs(mask: np.ndarray) -> list:
    """Index arrays of the runs of consecutive True samples in mask (M,), at least 2 long."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    return [run for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if len(run) >= 2]


def lateral_extents(cl: Centreline, tree, w_clear: float) -> tuple[np.ndarray, np.ndarray]:
    """(ext_r, ext_l) (M,) m: how far the ground reaches to the right and left of each sample
    before another part of the path is closer (within w_clear m, the road and pavement) or the
    inside of a tight turn folds over."""
    from scipy.ndimage import minimum_filter1d

    M = len(cl.s)
    steps = np.arange(0.5, 40.01, 0.5)
    ext = {}
    for side in (+1, -1):
        Q = cl.c[:, None, :] + side * steps[None, :, None] * cl.r[:, None, :]
        dist, _ = tree.query(Q[..., [0, 2]].reshape(-1, 2))
        dist = dist.reshape(M, len(steps))
        inner = (side * cl.kappa)[:, None] * steps[None, :] > 0.9
        bad = (dist < np.minimum(w_clear, steps[None, :] - 0.5)) | inner
        first = np.where(bad.any(1), bad.argmax(1), len(steps))
        e = np.where(first > 0, steps[np.maximum(first - 1, 0)], 0.25)
        ext[side] = minimum_filter1d(e, 3)
    return ext[+1], ext[-1]


def crossings(cl: Centreline, rng: np.random.Generator) -> np.ndarray:
    """Sorted arc lengths (m) of zebra crossings: 12 m before half the junction turns, and one
    per ~400 m anywhere."""
    turn_start = np.flatnonzero((np.abs(cl.kappa[1:]) > 1 / 40) & (np.abs(cl.kappa[:-1]) <= 1 / 40))
    cross = [cl.s[i] - 12.0 for i in turn_start if rng.random() < 0.5]
    cross += list(rng.uniform(cl.s[0], cl.s[-1], size=int((cl.s[-1] - cl.s[0]) / 400.0) + 1))
    return np.sort(np.asarray(cross, dtype=float))


def road_surfaces(street: Street, rng: np.random.Generator) -> None:
    """The road between the kerbs, and on each side the kerb face, the pavement, a flat grass
    verge (VERGE_FLAT_M) and beyond it grass falling away (VERGE_SLOPE) out to 40 m."""
    a = street.style.asphalt
    street.ribbon(street.left_edge, street.right_edge, 0.0, 0.0, ROAD, (a, a, a * 1.05))
    kerb_col = (0.45, 0.45, 0.43)
    pave_col = np.array([0.42, 0.4, 0.37]) * rng.uniform(0.8, 1.15)
    grass_col = np.array([0.16, 0.25, 0.08]) * rng.uniform(0.8, 1.2)
    pw = street.pw
    for side in (+1, -1):
        edge = street.edge(side)
        _kerb_face(street, side, kerb_col)
        lo, hi = (edge, edge + pw) if side > 0 else (-(edge + pw), -edge)
        street.ribbon(lo, hi, KERB_HEIGHT_M, KERB_HEIGHT_M, PAVEMENT, pave_col)
        flat = edge + pw + VERGE_FLAT_M
        lo, hi = (edge + pw, flat) if side > 0 else (-flat, -(edge + pw))
        street.ribbon(lo, hi, KERB_HEIGHT_M, KERB_HEIGHT_M, GRASS, grass_col)
        # beyond, the verge falls away gently, so ground of another street at another height
        # (KITTI trajectories climb) looks like an embankment rather than a floating slab

        def fall(lat, flat=flat):
            return KERB_HEIGHT_M - VERGE_SLOPE * np.maximum(np.abs(lat) - flat, 0.0)

        lo, hi = (flat, 40.0) if side > 0 else (-40.0, -flat)
        street.ribbon(lo, hi, fall, fall, GRASS, grass_col)


def _kerb_face(street: Street, side: int, colour) -> None:
    """Vertical kerb face (KERB_HEIGHT_M high, uv = (arc length, height) m) on ``side``, only
    where the road reaches the kerb (the lateral extent is at least the kerb offset)."""
    cl, M = street.cl, street.M
    edge = street.edge(side)
    has = (street.ext_r if side > 0 else street.ext_l) >= edge
    kerb_l = np.where(has, side * edge * np.ones(M), np.nan)
    P0 = street.gnd + kerb_l[:, None] * cl.r
    P1 = P0 - KERB_HEIGHT_M * cl.d
    UV0 = np.stack([cl.s, np.zeros(M)], 1)
    UV1 = np.stack([cl.s, np.full(M, KERB_HEIGHT_M)], 1)
    for run in runs(has):
        if side > 0:
            street.parts.quad_strip(P1[run], P0[run], UV1[run], UV0[run], KERB, colour, 0.0)
        else:
            street.parts.quad_strip(P0[run], P1[run], UV0[run], UV1[run], KERB, colour, 0.0)


def catcher_ground(street: Street) -> None:
    """Ground 4 cm below the road out to 12 m each side, then sloping down to 30 m, never
    clipped: it fills seams and crossings so that no ray escapes between ribbons."""
    cl, M, gnd = street.cl, street.M, street.gnd
    a = street.style.asphalt
    inner, outer = 12.0, 30.0
    drop = 0.04 + VERGE_SLOPE * (outer - inner)
    for l0, l1, d0, d1 in ((-outer, -inner, drop, 0.04), (-inner, inner, 0.04, 0.04), (inner, outer, 0.04, drop)):
        P0 = gnd + l0 * cl.r + d0 * cl.d
        P1 = gnd + l1 * cl.r + d1 * cl.d
        street.parts.quad_strip(P0, P1, np.stack([np.full(M, l0), cl.s], 1), np.stack([np.full(M, l1), cl.s], 1),
                                GROUND, (a * 1.1, a * 1.05, a), 0.0)


def terrain(parts: MeshParts, gnd: np.ndarray, tree, step: float = 4.0, reach: float = 90.0) -> None:
    """Grass terrain under everything within ``reach`` m of the path: a grid whose height
    follows the nearest road sample, 0.3 m below it and falling away 5 % beyond 15 m, so
    streets at different heights meet in embankments instead of floating slabs or holes."""
    xz = gnd[:, [0, 2]]
    lo, hi = xz.min(0) - reach, xz.max(0) + reach
    while np.prod(np.ceil((hi - lo) / step) + 1) > 1.5e6:  # bound memory on huge boxes
        step *= 1.5
    gx = np.arange(lo[0], hi[0] + step, step)
    gz = np.arange(lo[1], hi[1] + step, step)
    X, Z = np.meshgrid(gx, gz)
    d, idx = tree.query(np.stack([X.ravel(), Z.ravel()], 1))
    Y = gnd[idx, 1] + 0.3 + 0.05 * np.maximum(d - 15.0, 0.0)  # y is down
    keep = (d < reach).reshape(X.shape)
    V = np.stack([X.ravel(), Y, Z.ravel()], 1)
    ny, nx = X.shape
    ids = np.arange(ny * nx).reshape(ny, nx)
    cell = keep[:-1, :-1] & keep[1:, :-1] & keep[:-1, 1:] & keep[1:, 1:]
    a, b = ids[:-1, :-1][cell], ids[:-1, 1:][cell]
    c, e = ids[1:, 1:][cell], ids[1:, :-1][cell]
    if len(a) == 0:
        return
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, e], 1)])
    used = np.unique(F)
    remap = np.full(ny * nx, -1, np.int64)
    remap[used] = np.arange(len(used))
    parts.add(V[used], V[used][:, [0, 2]], remap[F], GRASS, (0.13, 0.2, 0.07), 0.5)
