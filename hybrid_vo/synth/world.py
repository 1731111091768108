"""Procedural urban driving world laid along a camera trajectory (pure maths, no I/O).

The trajectory is resampled into a road centreline (1 m steps). Along it the world builds,
per sample, ribbons for the road (lane markings live in its texture), kerbs, pavements, a
grass verge and a wide "catcher" ground just below everything (so no ray escapes through a
seam), then objects: building blocks of varied frontage, height and setback, street-light
poles, sign posts, trees and parked cars. Where the path comes back near itself (loops,
junctions crossed twice) ribbons are clipped where another part of the path is closer, and
objects are rejected when they would stand on a road or overlap another object, so long
KITTI trajectories (4500 frames of sequence 00) stay consistent.

Geometry is a triangle soup with, per vertex, surface coordinates ``uv`` in metres and, per
triangle, a material id, a base albedo and a per-object random number; textures.py turns
those into colour. Moving cars (optional) have their own mesh and a pose per frame.

Frames: world = first camera-0 frame (x right, y down, z forward); "down" is +y.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M, FRAME_RATE_HZ, arc_length, sequence_rng

# material ids (textures.py)
SKY, ROAD, KERB, PAVEMENT, GRASS, FACADE, ROOF, POLE, TRUNK, FOLIAGE, CAR_BODY, CAR_GLASS, \
    TYRE, SIGN, GROUND = range(15)
N_MATERIALS = 15

KERB_HEIGHT_M = 0.12
VERGE_FLAT_M = 8.0   # flat grass beyond the pavement, then it falls away
VERGE_SLOPE = 0.08
SAMPLE_STEP_M = 1.0
DOWN = np.array([0.0, 1.0, 0.0])


@dataclass
class MeshParts:
    """Growing triangle soup: vertices (V,3), uv (V,2) metres, triangles (T,3), and per
    triangle material (T,), albedo (T,3) linear RGB, object random number (T,)."""

    verts: list = field(default_factory=list)
    uvs: list = field(default_factory=list)
    tris: list = field(default_factory=list)
    mats: list = field(default_factory=list)     # per add: a scalar or (nt,) (expanded by finish)
    albedo: list = field(default_factory=list)   # per add: (3,) or (nt, 3)
    objrand: list = field(default_factory=list)  # per add: a scalar or (nt,)
    counts: list = field(default_factory=list)   # triangles per add
    n_verts: int = 0

    def add(self, V, UV, F, mat, albedo, objrand):
        """Vertices V (n,3), uv (n,2), triangles F (nt,3) indexing V, and their material,
        albedo and object random number: one for all, or one per triangle."""
        V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        self.verts.append(V)
        self.uvs.append(np.asarray(UV, dtype=np.float64).reshape(-1, 2))
        self.tris.append(F + self.n_verts)
        self.counts.append(len(F))
        # arrays are copied (a caller may change its own later), scalars kept as they are
        self.mats.append(mat.copy() if isinstance(mat, np.ndarray) else mat)
        self.albedo.append(albedo.copy() if isinstance(albedo, np.ndarray) else albedo)
        self.objrand.append(objrand.copy() if isinstance(objrand, np.ndarray) else objrand)
        self.n_verts += len(V)

    def quad_strip(self, P0, P1, UV0, UV1, mat, albedo, objrand):
        """Quads between two polylines P0 (N,3) and P1 (N,3) (consecutive samples)."""
        n = len(P0)
        if n < 2:
            return
        V = np.concatenate([P0, P1])
        UV = np.concatenate([UV0, UV1])
        i = np.arange(n - 1)
        a, b, c, d = i, i + 1, n + i + 1, n + i
        F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        self.add(V, UV, F, mat, albedo, objrand)

    def box(self, T, size, mat, albedo, objrand, mats_per_face=None, bottom=True, v0=0.0):
        """Axis-aligned box in the local frame T (4x4: x right, y down, z forward; origin at the
        centre of the bottom face), size (sx, sy_height, sz). Faces get uv in metres
        (horizontal along the face, height above the bottom plus ``v0``)."""
        sx, h, sz = size
        hx, hz = sx / 2, sz / 2
        faces = []  # (corners in local coords (4,3), uv (4,2), face index)
        # sides: +x, -x, +z, -z  (corners ordered bottom-left, bottom-right, top-right, top-left)
        faces.append((np.array([[hx, 0, hz], [hx, 0, -hz], [hx, -h, -hz], [hx, -h, hz]]),
                      np.array([[0, 0], [sz, 0], [sz, h], [0, h]]), 0))
        faces.append((np.array([[-hx, 0, -hz], [-hx, 0, hz], [-hx, -h, hz], [-hx, -h, -hz]]),
                      np.array([[0, 0], [sz, 0], [sz, h], [0, h]]), 1))
        faces.append((np.array([[-hx, 0, hz], [hx, 0, hz], [hx, -h, hz], [-hx, -h, hz]]),
                      np.array([[0, 0], [sx, 0], [sx, h], [0, h]]), 2))
        faces.append((np.array([[hx, 0, -hz], [-hx, 0, -hz], [-hx, -h, -hz], [hx, -h, -hz]]),
                      np.array([[0, 0], [sx, 0], [sx, h], [0, h]]), 3))
        faces.append((np.array([[-hx, -h, hz], [hx, -h, hz], [hx, -h, -hz], [-hx, -h, -hz]]),
                      np.array([[0, 0], [sx, 0], [sx, sz], [0, sz]]), 4))
        if bottom:
            faces.append((np.array([[-hx, 0, -hz], [hx, 0, -hz], [hx, 0, hz], [-hx, 0, hz]]),
                          np.array([[0, 0], [sx, 0], [sx, sz], [0, sz]]), 5))
        R, t = T[:3, :3], T[:3, 3]
        for corners, uv, fi in faces:
            m = mat if mats_per_face is None else mats_per_face[fi]
            V = corners @ R.T + t
            uv = uv.astype(np.float64)
            if fi < 4:
                uv[:, 1] += v0
            self.add(V, uv, [[0, 1, 2], [0, 2, 3]], m, albedo, objrand)

    def cone(self, T, radius, height, mat, albedo, objrand, n_seg=9):
        """Cone standing on the origin of frame T (y down), apex ``height`` above it."""
        a = np.linspace(0.0, 2 * np.pi, n_seg + 1)
        ring = np.stack([radius * np.cos(a), np.zeros_like(a), radius * np.sin(a)], 1)
        apex = np.array([[0.0, -height, 0.0]])
        V = np.concatenate([ring, np.repeat(apex, n_seg + 1, 0)]) @ T[:3, :3].T + T[:3, 3]
        slant = np.hypot(radius, height)
        UV = np.concatenate([np.stack([a * radius, np.zeros_like(a)], 1),
                             np.stack([a * radius * 0.5, np.full_like(a, slant)], 1)])
        i = np.arange(n_seg)
        F = np.stack([i, i + 1, n_seg + 1 + i], 1)
        self.add(V, UV, F, mat, albedo, objrand)

    def gable_roof(self, T, sx, sz, h, albedo, objrand):
        """Pitched roof on the frame T (origin at the centre of the eaves, y down): two slopes
        (ROOF) meeting in a ridge along z, and two gable triangles (FACADE colour of roof)."""
        hx, hz = sx / 2, sz / 2
        loc = np.array([[-hx, 0, -hz], [-hx, 0, hz], [0, -h, hz], [0, -h, -hz],
                        [hx, 0, -hz], [hx, 0, hz]], dtype=float)
        V = loc @ T[:3, :3].T + T[:3, 3]
        slope = float(np.hypot(hx, h))
        # left slope 0-1-2-3, right slope 4-5-2-3 (uv: along the ridge, up the slope)
        self.add(V[[0, 1, 2, 3]], [[0, 0], [sz, 0], [sz, slope], [0, slope]], [[0, 1, 2], [0, 2, 3]],
                 ROOF, albedo, objrand)
        self.add(V[[4, 5, 2, 3]], [[0, 0], [sz, 0], [sz, slope], [0, slope]], [[0, 1, 2], [0, 2, 3]],
                 ROOF, albedo, objrand)
        self.add(V[[0, 4, 3]], [[0, 0], [sx, 0], [hx, h]], [[0, 1, 2]], ROOF, albedo * 0.8, objrand)
        self.add(V[[1, 5, 2]], [[0, 0], [sx, 0], [hx, h]], [[0, 1, 2]], ROOF, albedo * 0.8, objrand)

    def ellipsoid(self, centre, radii, mat, albedo, objrand, n_lat=5, n_lon=8):
        """Low-polygon ellipsoid; uv = (azimuth arc length, height) in metres."""
        lat = np.linspace(0.0, np.pi, n_lat + 1)
        lon = np.linspace(0.0, 2 * np.pi, n_lon + 1)
        la, lo = np.meshgrid(lat, lon, indexing="ij")
        x = np.sin(la) * np.cos(lo) * radii[0]
        y = -np.cos(la) * radii[1]
        z = np.sin(la) * np.sin(lo) * radii[2]
        V = np.stack([x, y, z], -1).reshape(-1, 3) + centre
        UV = np.stack([lo * max(radii[0], radii[2]), -y + radii[1]], -1).reshape(-1, 2)
        idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
        a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        self.add(V, UV, F, mat, albedo, objrand)

    def finish(self) -> "Mesh":
        if not self.verts:
            z = np.zeros((0, 3))
            return Mesh(z.astype(np.float32), np.zeros((0, 2), np.float32), np.zeros((0, 3), np.int32),
                        np.zeros(0, np.uint8), np.zeros((0, 3), np.float32), np.zeros(0, np.float32))
        return Mesh(np.concatenate(self.verts).astype(np.float64), np.concatenate(self.uvs).astype(np.float32),
                    np.concatenate(self.tris).astype(np.int32), _expand(self.mats, self.counts, np.uint8, ()),
                    _expand(self.albedo, self.counts, np.float32, (3,)),
                    _expand(self.objrand, self.counts, np.float32, ()))


def _expand(values: list, counts: list, dtype, tail: tuple) -> np.ndarray:
    """(sum(counts),) + tail array of dtype: entry i (one value or one per triangle) over its
    counts[i] triangles."""
    out = np.empty((int(sum(counts)),) + tail, dtype=dtype)
    o = 0
    for v, n in zip(values, counts):
        out[o:o + n] = v
        o += n
    return out


@dataclass
class Mesh:
    """Triangle soup with texture attributes (see :class:`MeshParts`)."""

    vertices: np.ndarray  # (V,3) float64 metres
    uv: np.ndarray        # (V,2) float32 metres
    triangles: np.ndarray  # (T,3) int32
    material: np.ndarray  # (T,) uint8
    albedo: np.ndarray    # (T,3) float32 linear RGB
    objrand: np.ndarray   # (T,) float32 in [0,1)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)


@dataclass
class MovingCar:
    """A car driving along the centreline: arc length s(t) = s0 + direction * speed * t."""

    mesh: Mesh            # in the car frame (x right, y down, z forward, origin on the ground)
    lateral_m: float      # offset from the camera path, + right
    direction: int        # +1 with the camera, -1 oncoming
    speed_mps: float
    s0_m: float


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


@dataclass
class World:
    """Static mesh, moving cars, centreline and style of one procedural world."""

    static: Mesh
    cars: list
    centreline: Centreline
    style: WorldStyle
    seed: int

    def car_pose(self, car: MovingCar, t: float) -> np.ndarray | None:
        """T_world_car at time t (s), or None when the car is off the modelled street."""
        s = car.s0_m + car.direction * car.speed_mps * t
        cl = self.centreline
        if s < cl.s[0] + 5 or s > cl.s[-1] - 5:
            return None
        T = cl.frame_at(s, car.lateral_m)
        if car.direction < 0:
            T[:3, 0] *= -1
            T[:3, 2] *= -1
        return T


def _style(rng: np.random.Generator) -> WorldStyle:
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


class _Occupancy:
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


def _footprint_points(T, sx, sz, step=0.5):
    xs = np.linspace(-sx / 2, sx / 2, max(2, int(np.ceil(sx / step)) + 1))
    zs = np.linspace(-sz / 2, sz / 2, max(2, int(np.ceil(sz / step)) + 1))
    gx, gz = np.meshgrid(xs, zs)
    local = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], 1)
    P = local @ T[:3, :3].T + T[:3, 3]
    return P[:, [0, 2]]


def _car_mesh(rng: np.random.Generator, objrand: float) -> tuple[Mesh, float, float]:
    """A simple car (body, cabin, 4 wheels) in its own frame; returns (mesh, length, width)."""
    parts = MeshParts()
    L = rng.uniform(3.8, 4.8)
    W = rng.uniform(1.7, 1.9)
    colours = np.array([[0.6, 0.6, 0.62], [0.05, 0.05, 0.06], [0.7, 0.05, 0.04], [0.1, 0.15, 0.4],
                        [0.8, 0.8, 0.78], [0.25, 0.3, 0.28], [0.5, 0.35, 0.15]])
    col = colours[rng.integers(len(colours))] * rng.uniform(0.8, 1.1)
    body = np.eye(4)
    body[1, 3] = -0.3
    parts.box(body, (W, 0.75, L), CAR_BODY, col, objrand)
    cabin = np.eye(4)
    cabin[1, 3] = -1.05
    cabin[2, 3] = -0.2
    parts.box(cabin, (W * 0.9, rng.uniform(0.45, 0.6), L * 0.5), CAR_GLASS, col, objrand,
              mats_per_face=[CAR_GLASS, CAR_GLASS, CAR_GLASS, CAR_GLASS, CAR_BODY, CAR_BODY])
    for sxw in (-1, 1):
        for szw in (-1, 1):
            wh = np.eye(4)
            wh[:3, 3] = (sxw * (W / 2 - 0.12), 0.0, szw * (L / 2 - 0.8))
            parts.box(wh, (0.26, 0.62, 0.62), TYRE, (0.03, 0.03, 0.03), objrand)
    return parts.finish(), L, W


def build_world(poses_cam0: np.ndarray, seed: int = 0, moving_cars: int = 0, seq: str = "00") -> World:
    """Procedural world along T_world_cam0 poses (N,4,4), deterministic in (poses, seed).

    The steps draw from one random stream in a fixed order (style, crossings, ground colours,
    districts, then per side buildings, poles, trees, hedges and fences, parked cars, and last
    the moving cars), so each step's draws depend on all before it."""
    from scipy.spatial import cKDTree

    rng = sequence_rng(seq, seed, "world")
    style = _style(rng)
    cl = make_centreline(poses_cam0[:, :3, 3])
    tree = cKDTree(cl.c[:, [0, 2]])
    left_edge, right_edge = road_edges(style)
    ext_r, ext_l = _lateral_extents(cl, tree, max(-left_edge, right_edge) + style.pavement_width)
    street = _Street(cl=cl, style=style, parts=MeshParts(), tree=tree,
                     gnd=cl.c + CAMERA_HEIGHT_M * cl.d,  # road surface under the camera path
                     left_edge=left_edge, right_edge=right_edge, ext_l=ext_l, ext_r=ext_r)
    style.crossings = _crossings(cl, rng)
    _road_surfaces(street, rng)
    _catcher_ground(street)
    _terrain(street.parts, street.gnd, tree)
    street.district_at = _districts(rng, cl.s[0], cl.s[-1])
    for side in (+1, -1):
        _buildings(street, rng, side)
        _poles(street, rng, side)
        _trees(street, rng, side)
        _hedges_and_fences(street, rng, side)
        if style.parking > 0:
            _parked_cars(street, rng, side)
    cars = _moving_cars(rng, poses_cam0, cl, style, moving_cars)
    return World(static=street.parts.finish(), cars=cars, centreline=cl, style=style, seed=seed)


@dataclass
class _Street:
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
    occ: _Occupancy = field(default_factory=_Occupancy)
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
        pts = _footprint_points(T, sx, sz)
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
        for run in _runs(ok):
            self.parts.quad_strip(P0[run], P1[run], UV0[run], UV1[run], mat, albedo, objrand)


def _runs(mask: np.ndarray) -> list:
    """Index arrays of the runs of consecutive True samples in mask (M,), at least 2 long."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    return [run for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if len(run) >= 2]


def _lateral_extents(cl: Centreline, tree, w_clear: float) -> tuple[np.ndarray, np.ndarray]:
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


def _crossings(cl: Centreline, rng: np.random.Generator) -> np.ndarray:
    """Sorted arc lengths (m) of zebra crossings: 12 m before half the junction turns, and one
    per ~400 m anywhere."""
    turn_start = np.flatnonzero((np.abs(cl.kappa[1:]) > 1 / 40) & (np.abs(cl.kappa[:-1]) <= 1 / 40))
    cross = [cl.s[i] - 12.0 for i in turn_start if rng.random() < 0.5]
    cross += list(rng.uniform(cl.s[0], cl.s[-1], size=int((cl.s[-1] - cl.s[0]) / 400.0) + 1))
    return np.sort(np.asarray(cross, dtype=float))


def _road_surfaces(street: _Street, rng: np.random.Generator) -> None:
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


def _kerb_face(street: _Street, side: int, colour) -> None:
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
    for run in _runs(has):
        if side > 0:
            street.parts.quad_strip(P1[run], P0[run], UV1[run], UV0[run], KERB, colour, 0.0)
        else:
            street.parts.quad_strip(P0[run], P1[run], UV0[run], UV1[run], KERB, colour, 0.0)


def _catcher_ground(street: _Street) -> None:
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


def _districts(rng: np.random.Generator, s_min: float, s_max: float):
    """District of each stretch of ~150-300 m from s_min to s_max (arc length, m): returns
    district_at(s) -> "town" | "residential" | "open" (dense town twice as likely as open)."""
    district_edges = [s_min]
    while district_edges[-1] < s_max:
        district_edges.append(district_edges[-1] + rng.uniform(150.0, 300.0))
    district = rng.choice(["town", "town", "residential", "residential", "open"], size=len(district_edges))

    def district_at(s):
        return district[min(np.searchsorted(district_edges, s, side="right") - 1, len(district) - 1)]

    return district_at


def _building_shape(rng: np.random.Generator, kind: str) -> tuple:
    """(frontage, gap to the next, setback from the pavement, height, depth), metres, of a
    building in a district of ``kind``."""
    if kind == "town":
        frontage, gap = rng.uniform(8, 28), rng.uniform(0.0, 3.0) * (rng.random() < 0.5)
        setback, height, depth = rng.uniform(0.0, 2.0), rng.uniform(7, 22), rng.uniform(10, 16)
    elif kind == "residential":
        frontage, gap = rng.uniform(7, 14), rng.uniform(3, 10)
        setback, height, depth = rng.uniform(3.0, 9.0), rng.uniform(4.5, 9), rng.uniform(7, 11)
    else:
        frontage, gap = rng.uniform(8, 20), rng.uniform(30, 90)
        setback, height, depth = rng.uniform(8, 25), rng.uniform(4, 10), rng.uniform(8, 15)
    return frontage, gap, setback, height, depth


def _buildings(street: _Street, rng: np.random.Generator, side: int) -> None:
    """Building blocks along ``side`` behind the pavement: a box sunk 3 m into the ground (to sit
    on slopes), outside town mostly with a pitched roof whose ridge runs along the street."""
    cl, parts = street.cl, street.parts
    edge, pw = street.edge(side), street.pw
    s_max = cl.s[-1]
    s = cl.s[0] + rng.uniform(0, 5)
    while s < s_max:
        kind = street.district_at(s)
        frontage, gap, setback, height, depth = _building_shape(rng, kind)
        sc = s + frontage / 2
        lat = side * (edge + pw + setback + depth / 2)
        if sc < s_max:
            T = cl.frame_at(sc, lat)
            if street.place(T, depth, frontage, edge + pw - 0.2):  # x lateral, z along
                T2 = T.copy()
                T2[:3, 3] += 3.0 * T[:3, 1]  # sink 3 m to sit on slopes
                hue = rng.random()
                base = _facade_colour(rng)
                parts.box(T2, (depth, height + 3.0, frontage), FACADE, base, hue,
                          mats_per_face=[FACADE, FACADE, FACADE, FACADE, ROOF, ROOF], bottom=False, v0=-3.0)
                if kind != "town" and rng.random() < 0.7:  # pitched roof, ridge along the street
                    Tr = T.copy()
                    Tr[:3, 3] += -height * T[:3, 1]
                    parts.gable_roof(Tr, depth + 0.6, frontage + 0.6, rng.uniform(2.0, 4.0),
                                     _roof_colour(rng), rng.random())
        s += frontage + gap


def _poles(street: _Street, rng: np.random.Generator, side: int) -> None:
    """Street-light poles (5-8 m) every 18-40 m on the pavement 0.5 m from the kerb, some with
    a 0.7 m sign panel at 2.2 m."""
    cl, parts = street.cl, street.parts
    edge = street.edge(side)
    s = cl.s[0] + rng.uniform(0, 20)
    while s < cl.s[-1]:
        T = cl.frame_at(s, side * (edge + 0.5), KERB_HEIGHT_M)
        if street.place(T, 0.3, 0.3, edge + 0.2):
            hgt = rng.uniform(5.0, 8.0)
            parts.box(T, (0.16, hgt, 0.16), POLE, (0.35, 0.36, 0.38), rng.random())
            if rng.random() < 0.4:  # sign panel
                Tp = T.copy()
                Tp[:3, 3] += -2.2 * T[:3, 1] + side * -0.1 * T[:3, 0]
                Tp[:3, :3] = T[:3, :3]
                parts.box(Tp, (0.7, 0.7, 0.04), SIGN, _sign_colour(rng), rng.random())
        s += rng.uniform(18.0, 40.0)


def _trees(street: _Street, rng: np.random.Generator, side: int) -> None:
    """Trees every 6-18 m on the pavement (in the open also up to 6 m further out), half of
    them left out in town: a trunk with an ellipsoid crown, or outside town now and then a
    conifer (trunk and cone)."""
    cl, parts = street.cl, street.parts
    edge, pw = street.edge(side), street.pw
    s = cl.s[0] + rng.uniform(0, 10)
    while s < cl.s[-1]:
        kind = street.district_at(s)
        if kind == "town" and rng.random() < 0.5:
            s += rng.uniform(10, 30)
            continue
        lat = side * (edge + pw * rng.uniform(0.55, 0.9) + (rng.uniform(0, 6) if kind == "open" else 0))
        T = cl.frame_at(s, lat, KERB_HEIGHT_M)
        if street.place(T, 0.5, 0.5, edge + 0.5):
            green = np.array([0.1, 0.22, 0.05]) * rng.uniform(0.7, 1.3, size=3)
            if kind != "town" and rng.random() < 0.3:  # conifer
                trunk_h = rng.uniform(0.6, 1.2)
                parts.box(T, (0.25, trunk_h + 0.5, 0.25), TRUNK, (0.2, 0.13, 0.07), rng.random())
                Tc = T.copy()
                Tc[:3, 3] += -trunk_h * T[:3, 1]
                parts.cone(Tc, rng.uniform(1.0, 2.0), rng.uniform(4.0, 9.0), FOLIAGE, green * 0.7, rng.random())
            else:
                trunk_h = rng.uniform(1.8, 3.0)
                parts.box(T, (0.3, trunk_h + 0.5, 0.3), TRUNK, (0.2, 0.13, 0.07), rng.random())
                r = rng.uniform(1.2, 2.6)
                ctr = T[:3, 3] + (-(trunk_h + r * 0.8)) * T[:3, 1]
                parts.ellipsoid(ctr, (r, r * rng.uniform(0.8, 1.3), r), FOLIAGE, green, rng.random())
        s += rng.uniform(6.0, 18.0)


def _hedges_and_fences(street: _Street, rng: np.random.Generator, side: int) -> None:
    """Hedges (0.7-1.6 m high) or wooden fences (posts every 2 m, two rails) 4-20 m long along
    the back of the pavement, in residential and open districts only."""
    cl, parts = street.cl, street.parts
    edge, pw = street.edge(side), street.pw
    s = cl.s[0] + rng.uniform(0, 10)
    while s < cl.s[-1]:
        kind = street.district_at(s)
        length = rng.uniform(4.0, 20.0)
        if kind == "town" or rng.random() < 0.4:
            s += length + rng.uniform(2, 15)
            continue
        T = cl.frame_at(s + length / 2, side * (edge + pw + 0.4), KERB_HEIGHT_M)
        if street.place(T, 0.7, length, edge + pw - 0.1):
            if rng.random() < 0.6:
                parts.box(T, (0.7, rng.uniform(0.7, 1.6), length), FOLIAGE,
                          np.array([0.08, 0.18, 0.04]) * rng.uniform(0.7, 1.3, size=3), rng.random())
            else:  # fence: posts and two rails
                col = np.array([0.45, 0.35, 0.25]) * rng.uniform(0.6, 1.3)
                hgt = rng.uniform(0.8, 1.3)
                for z in np.arange(-length / 2, length / 2 + 1e-6, 2.0):
                    Tp = T.copy()
                    Tp[:3, 3] += z * T[:3, 2]
                    parts.box(Tp, (0.08, hgt, 0.08), POLE, col, rng.random())
                for y in (0.35 * hgt, 0.85 * hgt):
                    Tr = T.copy()
                    Tr[:3, 3] += -y * T[:3, 1]
                    parts.box(Tr, (0.04, 0.1, length), POLE, col, rng.random())
        s += length + rng.uniform(2, 15)


def _parked_cars(street: _Street, rng: np.random.Generator, side: int) -> None:
    """Cars in the parking strip of ``side`` with gaps of 0.6-3 m (a quarter of the places
    empty); on the left some face the other way."""
    cl, parts = street.cl, street.parts
    edge = street.edge(side)
    s = cl.s[0] + rng.uniform(0, 10)
    while s < cl.s[-1]:
        if rng.random() < 0.25:
            s += rng.uniform(5, 25)
            continue
        mesh, L, W = _car_mesh(rng, rng.random())
        T = cl.frame_at(s, side * (edge - 0.3 - street.style.parking / 2))
        if rng.random() < 0.5 and side < 0:  # some park facing the other way
            T[:3, 0] *= -1
            T[:3, 2] *= -1
        if street.place(T, W, L, 1.6 + W / 2):
            V = mesh.vertices @ T[:3, :3].T + T[:3, 3]
            parts.add(V, mesh.uv, mesh.triangles, mesh.material, mesh.albedo, mesh.objrand)
        s += L + rng.uniform(0.6, 3.0)


def _moving_cars(rng: np.random.Generator, poses_cam0: np.ndarray, cl: Centreline, style: WorldStyle,
                 n_cars: int) -> list:
    """``n_cars`` MovingCar on the lanes left of the camera's (oncoming on two-lane roads and on
    the far half of four), 6-13 m/s, each passing the camera at a random time of the drive."""
    cars = []
    if n_cars <= 0:
        return cars
    t_end = len(poses_cam0) / FRAME_RATE_HZ
    cam_s = _camera_arclength(poses_cam0, cl)
    lanes_other = [-(j * style.lane_width) for j in range(1, style.n_lanes)]
    for _ in range(int(n_cars)):
        mesh, L, W = _car_mesh(rng, rng.random())
        lateral = float(rng.choice(lanes_other))
        direction = -1 if (style.n_lanes == 2 or lateral <= -style.n_lanes / 2 * style.lane_width) else 1
        speed = float(rng.uniform(6.0, 13.0))
        t_pass = rng.uniform(0, t_end)
        s_pass = np.interp(t_pass, np.arange(len(cam_s)) / FRAME_RATE_HZ, cam_s)
        if direction > 0:
            s_pass += rng.uniform(8.0, 30.0)
        s0 = s_pass - direction * speed * t_pass
        cars.append(MovingCar(mesh, lateral, direction, speed, float(s0)))
    return cars


def _terrain(parts: MeshParts, gnd: np.ndarray, tree, step: float = 4.0, reach: float = 90.0) -> None:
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


def _camera_arclength(poses, cl: Centreline) -> np.ndarray:
    from scipy.spatial import cKDTree

    idx = cKDTree(cl.c).query(poses[:, :3, 3])[1]
    return cl.s[idx]


def _facade_colour(rng) -> np.ndarray:
    palette = np.array([[0.55, 0.5, 0.42], [0.6, 0.35, 0.25], [0.7, 0.68, 0.6], [0.45, 0.45, 0.47],
                        [0.75, 0.65, 0.45], [0.5, 0.3, 0.2], [0.62, 0.6, 0.55], [0.35, 0.38, 0.42]])
    return palette[rng.integers(len(palette))] * rng.uniform(0.75, 1.1, size=3)


def _roof_colour(rng) -> np.ndarray:
    palette = np.array([[0.45, 0.15, 0.1], [0.3, 0.3, 0.32], [0.5, 0.25, 0.15], [0.2, 0.2, 0.22]])
    return palette[rng.integers(len(palette))] * rng.uniform(0.8, 1.15, size=3)


def _sign_colour(rng) -> np.ndarray:
    palette = np.array([[0.05, 0.15, 0.6], [0.75, 0.05, 0.05], [0.8, 0.7, 0.1], [0.8, 0.8, 0.8]])
    return palette[rng.integers(len(palette))]
