"""The triangle soup of a procedural world: material ids, the :class:`MeshParts` builder
(boxes, quad strips, cylinders, each vertex with surface coordinates ``uv`` in metres, each
triangle with a material id, a base albedo and a per-object random number) and the finished
:class:`Mesh`. textures.py turns the materials into colour."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


# material ids (textures.py)
SKY, ROAD, KERB, PAVEMENT, GRASS, FACADE, ROOF, POLE, TRUNK, FOLIAGE, CAR_BODY, CAR_GLASS, \
    TYRE, SIGN, GROUND = range(15)


N_MATERIALS = 15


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
