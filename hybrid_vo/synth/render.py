"""CPU ray casting of a procedural world with Open3D's RaycastingScene (Embree).

For one camera pose the renderer casts one ray per pixel centre, shades the hits
(textures.py) and returns colour, metric z-depth (0 = sky) and, given the next pose, the
exact optical flow of every pixel (its 3D hit point moved with its object, projected into
the next frame; sky pixels get the rotation-only flow of points at infinity) and a mask of
moving-object pixels. Static geometry lives in one scene built once; moving cars are put in
a small scene per time step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.geometry.se3 import invert
from hybrid_vo.synth import world as W
from hybrid_vo.synth.textures import Shader, to_srgb8

_INVALID = np.uint32(0xFFFFFFFF)
CAR_RANGE_M = 250.0  # moving cars farther than this from the camera are left out


@dataclass
class View:
    """One rendered view: rgb (H,W,3) uint8, depth (H,W) float32 metres (0 = sky),
    flow (H,W,2) float32 pixels to the next frame or None, moving (H,W) bool."""

    rgb: np.ndarray
    depth: np.ndarray
    flow: np.ndarray | None
    moving: np.ndarray


def _scene(vertices: np.ndarray, triangles: np.ndarray):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    if len(triangles):
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)))
    return scene


class Renderer:
    """Renders views of ``world`` with pinhole intrinsics ``intr``."""

    def __init__(self, world: "W.World", intr: Intrinsics, nthreads: int = 0):
        self.world = world
        self.intr = intr
        self.nthreads = nthreads
        self.static = world.static
        self.scene = _scene(self.static.vertices, self.static.triangles)
        self.shader = Shader(world.style, world.seed)
        u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
        y = (v - intr.cy) / intr.fy
        x = (u - intr.cx - intr.skew * y) / intr.fx
        self.dirs_cam = np.stack([x, y, np.ones_like(x)], -1).reshape(-1, 3)  # z = 1: t_hit is z-depth
        self._dyn_cache: dict = {}

    # -- moving cars ------------------------------------------------------------------
    def _dynamic(self, t: float, cam_pos: np.ndarray):
        """(scene, per-triangle car index, attribute arrays, poses) of the cars at time t."""
        key = round(t * 1000)
        if key in self._dyn_cache:
            return self._dyn_cache[key]
        verts, tris, idx, uv, mat, alb, orand, poses = [], [], [], [], [], [], [], {}
        nv = 0
        for ci, car in enumerate(self.world.cars):
            T = self.world.car_pose(car, t)
            if T is None or np.linalg.norm(T[:3, 3] - cam_pos) > CAR_RANGE_M:
                continue
            poses[ci] = T
            m = car.mesh
            verts.append(m.vertices @ T[:3, :3].T + T[:3, 3])
            tris.append(m.triangles + nv)
            nv += len(m.vertices)
            idx.append(np.full(len(m.triangles), ci, np.int32))
            uv.append(m.uv[m.triangles])
            mat.append(m.material)
            alb.append(m.albedo)
            orand.append(m.objrand)
        if not verts:
            out = None
        else:
            out = (_scene(np.concatenate(verts), np.concatenate(tris)), np.concatenate(idx),
                   np.concatenate(uv), np.concatenate(mat), np.concatenate(alb), np.concatenate(orand), poses)
        if len(self._dyn_cache) > 4:
            self._dyn_cache.pop(next(iter(self._dyn_cache)))
        self._dyn_cache[key] = out
        return out

    def car_pose(self, ci: int, t: float) -> np.ndarray | None:
        return self.world.car_pose(self.world.cars[ci], t)

    # -- rendering ----------------------------------------------------------------------
    def render(self, T_world_cam: np.ndarray, t: float, T_world_cam_next: np.ndarray | None = None,
               t_next: float | None = None) -> View:
        """Render the camera at pose T_world_cam (4x4) at time t (s); with the next pose (and
        time) also the flow to it."""
        import open3d as o3d

        intr = self.intr
        H, Wd = intr.height, intr.width
        R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
        dirs = self.dirs_cam @ R.T
        rays = np.empty((len(dirs), 6), np.float32)
        rays[:, :3] = o
        rays[:, 3:] = dirs
        rays_t = o3d.core.Tensor(rays)
        ans = self.scene.cast_rays(rays_t, nthreads=self.nthreads)
        t_hit = ans["t_hit"].numpy().astype(np.float64)
        prim = ans["primitive_ids"].numpy()
        bary = ans["primitive_uvs"].numpy()
        nrm = ans["primitive_normals"].numpy()
        n = len(dirs)
        hit = np.isfinite(t_hit)
        car_of = np.full(n, -1, np.int32)

        dyn = self._dynamic(t, o) if self.world.cars else None
        if dyn is not None:
            dscene, d_idx, d_uv, d_mat, d_alb, d_orand, d_poses = dyn
            a2 = dscene.cast_rays(rays_t, nthreads=self.nthreads)
            t2 = a2["t_hit"].numpy().astype(np.float64)
            closer = np.isfinite(t2) & (t2 < t_hit)
            car_prim = a2["primitive_ids"].numpy()
            t_hit = np.where(closer, t2, t_hit)
            bary[closer] = a2["primitive_uvs"].numpy()[closer]
            nrm[closer] = a2["primitive_normals"].numpy()[closer]
            hit = hit | closer
            car_of[closer] = d_idx[car_prim[closer]]
        else:
            closer = np.zeros(n, bool)

        st = hit & ~closer
        ids = np.flatnonzero(hit)
        # gather per-hit attributes
        m = self.static
        mat = np.zeros(n, np.uint8)
        base = np.zeros((n, 3), np.float32)
        orand = np.zeros(n, np.float32)
        uv = np.zeros((n, 2), np.float32)
        b1, b2 = bary[:, 0], bary[:, 1]
        b0 = 1.0 - b1 - b2
        if st.any():
            tri = prim[st].astype(np.int64)
            F = m.triangles[tri]
            uv[st] = (b0[st, None] * m.uv[F[:, 0]] + b1[st, None] * m.uv[F[:, 1]] + b2[st, None] * m.uv[F[:, 2]])
            mat[st] = m.material[tri]
            base[st] = m.albedo[tri]
            orand[st] = m.objrand[tri]
        if closer.any():
            tri = car_prim[closer].astype(np.int64)
            U = d_uv[tri]  # (k, 3, 2)
            uv[closer] = b0[closer, None] * U[:, 0] + b1[closer, None] * U[:, 1] + b2[closer, None] * U[:, 2]
            mat[closer] = d_mat[tri]
            base[closer] = d_alb[tri]
            orand[closer] = d_orand[tri]

        X = o + dirs * np.where(hit, t_hit, 0.0)[:, None]  # world hit points (float64)
        radiance = np.empty((n, 3), np.float32)
        dn = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        if len(ids):
            cosang = np.abs(np.sum(nrm[ids] * dn[ids], axis=1))
            fp = (t_hit[ids] / intr.fx / np.maximum(cosang, 0.12)).astype(np.float32)
            alb = self.shader.albedo(mat[ids], uv[ids], X[ids], fp, base[ids], orand[ids])
            radiance[ids] = self.shader.shade(alb, nrm[ids].astype(np.float32), dn[ids].astype(np.float32),
                                              mat[ids])
        sky = ~hit
        if sky.any():
            radiance[sky] = self.shader.sky(dirs[sky])
        rgb = to_srgb8(radiance).reshape(H, Wd, 3)
        depth = np.where(hit, t_hit, 0.0).astype(np.float32).reshape(H, Wd)
        moving = (car_of >= 0).reshape(H, Wd)

        flow = None
        if T_world_cam_next is not None:
            t_next = t + 0.1 if t_next is None else t_next
            Xn = X.copy()
            for ci in np.unique(car_of[car_of >= 0]):
                Tk = d_poses[int(ci)]
                Tk1 = self.car_pose(int(ci), t_next)
                if Tk1 is None:
                    continue
                sel = car_of == ci
                M = Tk1 @ invert(Tk)
                Xn[sel] = Xn[sel] @ M[:3, :3].T + M[:3, 3]
            Tn = invert(T_world_cam_next)
            Pc = Xn @ Tn[:3, :3].T + Tn[:3, 3]
            # sky: a point at infinity along the ray only sees the rotation
            Pc[sky] = dirs[sky] @ Tn[:3, :3].T
            with np.errstate(divide="ignore", invalid="ignore"):
                zc = Pc[:, 2]
                y = Pc[:, 1] / zc
                x = Pc[:, 0] / zc
            un = intr.fx * x + intr.skew * y + intr.cx
            vn = intr.fy * y + intr.cy
            u0 = np.tile(np.arange(Wd, dtype=np.float64), H)
            v0 = np.repeat(np.arange(H, dtype=np.float64), Wd)
            fl = np.stack([un - u0, vn - v0], -1)
            bad = ~np.isfinite(fl).all(1) | (zc <= 1e-6)
            fl[bad] = 0.0  # behind the next camera: no meaningful flow (never in practice)
            flow = fl.astype(np.float32).reshape(H, Wd, 2)
        return View(rgb=rgb, depth=depth, flow=flow, moving=moving)
