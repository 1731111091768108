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


def _rotate(P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rows of P (N,3) rotated by R (3,3): P @ R.T (einsum: numpy's matmul is slow for
    tall (N,3) x (3,3) products)."""
    return np.einsum("ij,kj->ik", P, R)


def _scene(vertices: np.ndarray, triangles: np.ndarray):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    if len(triangles):
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)))
    return scene


class Renderer:
    """Renders views of ``world`` with pinhole intrinsics ``intr``."""

    def __init__(self, world: "W.World", intr: Intrinsics, nthreads: int = 0, shadows: bool = True,
                 supersample: int = 1):
        self.world = world
        self.shadows = shadows
        self.supersample = int(supersample)
        self.intr = intr
        self.nthreads = nthreads
        self.static = world.static
        self.scene = _scene(self.static.vertices, self.static.triangles)
        self.shader = Shader(world.style, world.seed)
        u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
        y = (v - intr.cy) / intr.fy
        x = (u - intr.cx - intr.skew * y) / intr.fx
        # z = 1 in the camera frame, so t_hit is the z-depth
        self.dirs_cam = np.stack([x, y, np.ones_like(x)], -1).reshape(-1, 3).astype(np.float32)
        self._u0, self._v0 = u.ravel(), v.ravel()
        self._sub_dirs = []
        ss = self.supersample
        for oy in (np.arange(ss) + 0.5) / ss - 0.5:
            for ox in (np.arange(ss) + 0.5) / ss - 0.5:
                ys = (v + oy - intr.cy) / intr.fy
                xs = (u + ox - intr.cx - intr.skew * ys) / intr.fx
                self._sub_dirs.append(np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3).astype(np.float32))
        self._uv_tri = self.static.uv[self.static.triangles]  # (T, 3, 2)
        self._dyn_cache: dict = {}
        self._car_centre, self._car_radius = [], []
        for car in world.cars:
            V = car.mesh.vertices
            c = 0.5 * (V.min(0) + V.max(0))
            self._car_centre.append(c)
            self._car_radius.append(float(np.linalg.norm(V - c, axis=1).max()) + 0.05)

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

    def _car_candidates(self, cams, car_poses: dict) -> np.ndarray:
        """(n_views * H * W,) bool: rays that may hit a moving car (inside the projection of
        each car's bounding sphere), so the car scene is cast only where it matters."""
        intr = self.intr
        H, Wd = intr.height, intr.width
        out = np.zeros((len(cams), H, Wd), bool)
        for i, (T, _) in enumerate(cams):
            Tinv = invert(T)
            for ci, Tc in car_poses.items():
                r = self._car_radius[ci]
                centre = Tc[:3, :3] @ self._car_centre[ci] + Tc[:3, 3]
                p = Tinv[:3, :3] @ centre + Tinv[:3, 3]
                if p[2] < -r:
                    continue
                if p[2] <= r + 0.1:
                    out[i] = True
                    break
                u = intr.fx * p[0] / p[2] + intr.cx
                v = intr.fy * p[1] / p[2] + intr.cy
                # sphere outline: radius grows off-axis (up to 1/cos^2 of the view angle)
                rad = max(intr.fx, intr.fy) * r / (p[2] - r) * (1 + (p[0] ** 2 + p[1] ** 2) / p[2] ** 2) + 2
                u0, u1 = int(max(np.floor(u - rad), 0)), int(min(np.ceil(u + rad), Wd - 1))
                v0, v1 = int(max(np.floor(v - rad), 0)), int(min(np.ceil(v + rad), H - 1))
                if u0 <= u1 and v0 <= v1:
                    out[i, v0:v1 + 1, u0:u1 + 1] = True
        return out.reshape(-1)

    def car_pose(self, ci: int, t: float) -> np.ndarray | None:
        return self.world.car_pose(self.world.cars[ci], t)

    # -- rendering ----------------------------------------------------------------------
    def render(self, T_world_cam: np.ndarray, t: float, T_world_cam_next: np.ndarray | None = None,
               t_next: float | None = None) -> View:
        """Render the camera at pose T_world_cam (4x4) at time t (s); with the next pose (and
        time, default t + 0.1 s) also the flow to it."""
        return self.render_views([(T_world_cam, T_world_cam_next)], t, t_next)[0]

    def render_views(self, cams, t: float, t_next: float | None = None) -> list:
        """Render several cameras at the same time t in one batch of rays.

        cams: list of (T_world_cam, T_world_cam_next or None). Returns a list of :class:`View`.
        Depth, flow and the moving mask are those of the pixel centres; with supersampling
        the colour is the mean radiance of s x s sub-pixel rays (geometric anti-aliasing).
        """
        intr = self.intr
        H, Wd = intr.height, intr.width
        npx = H * Wd
        n = npx * len(cams)
        dyn = self._dynamic(t, cams[0][0][:3, 3]) if self.world.cars else None
        cand = None if dyn is None else np.flatnonzero(self._car_candidates(cams, dyn[6]))
        rays = self._rays(cams, self.dirs_cam)
        dirs = rays[:, 3:]
        t_hit, car_of, ids, X, radiance = self._trace(rays, cand, dyn, 1.0, shade=self.supersample == 1)
        if self.supersample > 1:
            radiance = np.zeros((n, 3), np.float32)
            for sub in self._sub_dirs:
                radiance += self._trace(self._rays(cams, sub), cand, dyn, 1.0 / self.supersample)[4]
            radiance *= np.float32(1.0 / len(self._sub_dirs))
        hit = np.isfinite(t_hit)
        st = self.world.style
        rgb = to_srgb8(radiance * st.white_balance.astype(np.float32), st.exposure)
        depth = np.where(hit, t_hit, 0.0).astype(np.float32)

        views = []
        for i, (T, T_next) in enumerate(cams):
            sl = slice(i * npx, (i + 1) * npx)
            moving = np.zeros(npx, bool) if car_of is None else car_of[sl] >= 0
            flow = None
            if T_next is not None:
                flow = self._flow(i, npx, T_next, ids, X, car_of, dyn, t, t_next, dirs[sl], hit[sl])
            views.append(View(rgb=rgb[sl].reshape(H, Wd, 3), depth=depth[sl].reshape(H, Wd),
                              flow=flow, moving=moving.reshape(H, Wd)))
        return views

    def _rays(self, cams, dirs_cam) -> np.ndarray:
        """(n_views * H * W, 6) float32 world rays of the cameras for camera-frame directions."""
        npx = len(dirs_cam)
        rays = np.empty((npx * len(cams), 6), np.float32)
        for i, (T, _) in enumerate(cams):
            rays[i * npx:(i + 1) * npx, :3] = T[:3, 3]
            rays[i * npx:(i + 1) * npx, 3:] = _rotate(dirs_cam, T[:3, :3].astype(np.float32))
        return rays

    def _trace(self, rays, cand, dyn, px_scale, shade=True):
        """Cast and shade rays (n,6): returns t_hit (n,) (z-depth for z=1 directions),
        car index per ray (n,) or None, hit ray indices, their world points, radiance (n,3).
        cand: indices of rays that may hit moving cars; px_scale: pixel size factor of the
        texture filter footprint (1/s for sub-pixel rays); shade=False: geometry only
        (radiance None)."""
        n = len(rays)
        dirs = rays[:, 3:]
        t_hit, prim, bary, nrm, car_of, car_prim = self._cast(rays, cand, dyn)
        hit = np.isfinite(t_hit)
        ids = np.flatnonzero(hit)
        th = t_hit[ids]
        X = rays[ids, :3] + dirs[ids] * th[:, None]  # world hit points
        if not shade:
            return t_hit, car_of, ids, X, None
        uv, mat, base, orand = self._surface(ids, prim, bary, car_of, car_prim, dyn)
        d_hit = dirs[ids]
        inv_len = 1.0 / np.sqrt(np.einsum("ij,ij->i", d_hit, d_hit))
        nh = nrm[ids]
        cosang = np.abs(np.einsum("ij,ij->i", nh, d_hit)) * inv_len
        fp = th * np.float32(px_scale / self.intr.fx) / np.maximum(cosang, 0.12)
        alb = self.shader.albedo(mat, uv, X, fp, base, orand)
        # normals towards the viewer, then cast shadows of the static scene (sun rays)
        facing = np.einsum("ij,ij->i", nh, d_hit) > 0
        nf = np.where(facing[:, None], -nh, nh).astype(np.float32)
        sun_visible = self._sun_visibility(X, nf) if self.shadows else None
        radiance = np.empty((n, 3), np.float32)
        radiance[ids] = self.shader.shade(alb, nf, sun_visible)
        sky = np.flatnonzero(~hit)
        if len(sky):
            radiance[sky] = self.shader.sky(dirs[sky])
        return t_hit, car_of, ids, X, radiance

    def _cast(self, rays, cand, dyn):
        """Rays (n,6) cast into the static scene, and the candidates ``cand`` also into the car
        scene of ``dyn`` (the nearer hit wins). Returns t_hit (n,) (inf = sky), static primitive
        ids (n,), barycentric uv (n,2), normals (n,3), and, when some ray hits a car, the car
        index per ray (n,) int32 (-1: not a car) and car primitive ids (n,) uint32 (else None)."""
        import open3d as o3d

        ans = self.scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.nthreads)
        t_hit = ans["t_hit"].numpy()
        prim = ans["primitive_ids"].numpy()
        bary = ans["primitive_uvs"].numpy()
        nrm = ans["primitive_normals"].numpy()
        car_of = car_prim = None
        if dyn is None or not len(cand):
            return t_hit, prim, bary, nrm, car_of, car_prim
        n = len(rays)
        a2 = dyn[0].cast_rays(o3d.core.Tensor(rays[cand]), nthreads=self.nthreads)
        t2 = a2["t_hit"].numpy()
        closer_c = t2 < t_hit[cand]  # inf < inf is False
        if closer_c.any():
            sel = cand[closer_c]
            car_prim = np.zeros(n, np.uint32)
            car_prim[sel] = a2["primitive_ids"].numpy()[closer_c]
            t_hit = t_hit.copy()
            t_hit[sel] = t2[closer_c]
            bary = bary.copy()
            bary[sel] = a2["primitive_uvs"].numpy()[closer_c]
            nrm = nrm.copy()
            nrm[sel] = a2["primitive_normals"].numpy()[closer_c]
            car_of = np.full(n, -1, np.int32)
            car_of[sel] = dyn[1][car_prim[sel]]
        return t_hit, prim, bary, nrm, car_of, car_prim

    def _surface(self, ids, prim, bary, car_of, car_prim, dyn):
        """Texture attributes at the hit rays ``ids`` (k,) (see :meth:`_cast` for the rest):
        uv (k,2) metres interpolated with the barycentrics, material (k,) uint8, base albedo
        (k,3) float32 and object random number (k,) float32, from the static mesh or the car."""
        m = self.static
        b1 = bary[ids, 0][:, None]
        b2 = bary[ids, 1][:, None]
        b0 = 1.0 - b1 - b2

        def interp(U):  # (k, 3, 2) vertex uv of the hit triangles -> (k, 2)
            return U[:, 0] * b0 + U[:, 1] * b1 + U[:, 2] * b2

        if car_of is None:
            tri = prim[ids]
            return interp(self._uv_tri[tri]), m.material[tri], m.albedo[tri], m.objrand[tri]
        _, _, d_uv, d_mat, d_alb, d_orand, _ = dyn
        on_car = car_of[ids] >= 0
        st = ~on_car
        tri_s = prim[ids[st]]
        tri_c = car_prim[ids[on_car]]
        U = np.empty((len(ids), 3, 2), np.float32)
        U[st] = self._uv_tri[tri_s]
        U[on_car] = d_uv[tri_c]
        mat = np.empty(len(ids), np.uint8)
        base = np.empty((len(ids), 3), np.float32)
        orand = np.empty(len(ids), np.float32)
        mat[st], mat[on_car] = m.material[tri_s], d_mat[tri_c]
        base[st], base[on_car] = m.albedo[tri_s], d_alb[tri_c]
        orand[st], orand[on_car] = m.objrand[tri_s], d_orand[tri_c]
        return interp(U), mat, base, orand

    def _sun_visibility(self, X, nf) -> np.ndarray:
        """(k,) float32: 1 where the hit point X (k,3) sees the sun past the static scene, 0 in a
        cast shadow or facing away (normals nf (k,3) turned towards the viewer)."""
        import open3d as o3d

        sun = self.world.style.sun_dir.astype(np.float32)
        lit = np.flatnonzero(nf @ sun > 0)
        sun_visible = np.zeros(len(X), np.float32)
        if len(lit):
            srays = np.empty((len(lit), 6), np.float32)
            srays[:, :3] = X[lit] + 0.02 * nf[lit]
            srays[:, 3:] = sun
            occl = self.scene.test_occlusions(o3d.core.Tensor(srays), tnear=0.0, tfar=500.0,
                                              nthreads=self.nthreads).numpy()
            sun_visible[lit] = ~occl
        return sun_visible

    def _flow(self, i, npx, T_next, ids, X, car_of, dyn, t, t_next, dirs, hit):
        """Flow of view i's pixels to the camera at T_next (see module doc)."""
        intr = self.intr
        t_next = t + 0.1 if t_next is None else t_next
        lo, hi = np.searchsorted(ids, [i * npx, (i + 1) * npx])
        pix = ids[lo:hi] - i * npx
        Xv = X[lo:hi].astype(np.float64)
        if car_of is not None:
            cv = car_of[ids[lo:hi]]
            d_poses = dyn[6]
            for ci in np.unique(cv[cv >= 0]):
                Tk1 = self.car_pose(int(ci), t_next)
                if Tk1 is None:
                    continue
                sel = cv == ci
                M = Tk1 @ invert(d_poses[int(ci)])
                Xv[sel] = _rotate(Xv[sel], M[:3, :3]) + M[:3, 3]
        Tn = invert(T_next)
        Pc = np.empty((npx, 3))
        Pc[pix] = _rotate(Xv, Tn[:3, :3]) + Tn[:3, 3]
        sky = ~hit
        # sky: a point at infinity along the ray only sees the rotation
        Pc[sky] = _rotate(dirs[sky].astype(np.float64), Tn[:3, :3])
        with np.errstate(divide="ignore", invalid="ignore"):
            zc = Pc[:, 2]
            y = Pc[:, 1] / zc
            x = Pc[:, 0] / zc
            fl = np.stack([intr.fx * x + intr.skew * y + intr.cx - self._u0,
                           intr.fy * y + intr.cy - self._v0], -1)
        bad = ~np.isfinite(fl).all(1) | (zc <= 1e-6)
        fl[bad] = 0.0  # behind the next camera: no meaningful flow (never in practice)
        return fl.astype(np.float32).reshape(intr.height, intr.width, 2)
