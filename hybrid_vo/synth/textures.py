"""Procedural, anti-aliased surface textures and lighting (pure maths, no I/O).

Every texture is a function of coordinates attached to the surface (uv in metres, or world
x/z for the ground), so a surface point has the same colour in every frame and in both
cameras: warping with exact depth/pose/flow reproduces it (Lambertian, view-independent
shading). Detail is band-limited noise sampled from a periodic tile at several octaves;
octaves and pattern edges finer than the pixel footprint are faded out (texture-space
filtering), which keeps the images free of aliasing at 320x96 without supersampling.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hybrid_vo.synth import mesh as M
from hybrid_vo.synth.street import WorldStyle, road_edges

TILE = 256
_FEATURE_TEXELS = 6.0  # typical feature size of the tile's noise, in texels


def _hash01(*ints) -> np.ndarray:
    """Deterministic hash of integer arrays -> float32 in [0, 1)."""
    h = np.uint64(0x9E3779B97F4A7C15)
    out = np.zeros(np.broadcast(*ints).shape, dtype=np.uint64)
    with np.errstate(over="ignore"):  # wrap-around multiplication is the point
        for i, a in enumerate(ints):
            a = np.asarray(a).astype(np.int64).astype(np.uint64)
            out = out ^ ((a + np.uint64(0x632BE59BD9B4E019 + i * 0x1234567)) * h)
            out = out ^ (out >> np.uint64(29))
            out = out * np.uint64(0xBF58476D1CE4E5B9)
            out = out ^ (out >> np.uint64(32))
    return ((out >> np.uint64(40)).astype(np.float64) / float(1 << 24)).astype(np.float32)


class NoiseBank:
    """A periodic band-limited noise tile (zero mean, unit std) and filtered fBm on it."""

    def __init__(self, seed: int = 0):
        rng = np.random.default_rng(seed + 7919)
        white = rng.normal(size=(TILE, TILE))
        fy = np.fft.fftfreq(TILE)[:, None]
        fx = np.fft.fftfreq(TILE)[None, :]
        f = np.sqrt(fx ** 2 + fy ** 2)
        f0 = 1.0 / _FEATURE_TEXELS
        band = np.exp(-0.5 * ((f - f0) / (0.45 * f0)) ** 2)
        tile = np.real(np.fft.ifft2(np.fft.fft2(white) * band))
        tile = (tile - tile.mean()) / tile.std()
        self.tile = tile.astype(np.float32)

    def sample(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear lookup at texel coordinates (u, v) (1-D arrays, wraps around)."""
        import cv2

        n = u.size
        if n == 0:
            return np.zeros(u.shape, np.float32)
        cols = 4096 if n > 4096 else n
        rows = -(-n // cols)
        mu = np.zeros(rows * cols, np.float32)
        mv = np.zeros(rows * cols, np.float32)
        # wrap into the tile (remap's fixed-point maps hold only 16-bit coordinates)
        mu[:n] = u - np.floor(u * (1.0 / TILE)) * TILE
        mv[:n] = v - np.floor(v * (1.0 / TILE)) * TILE
        out = cv2.remap(self.tile, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_WRAP)
        return out.reshape(-1)[:n]

    def fbm(self, u, v, footprint, wavelength, octaves=4, gain=0.55, salt=0.0, aniso=1.0):
        """Sum of octaves of noise with feature size ``wavelength`` metres halving per octave;
        octaves finer than ~3 pixels fade, below 1.5 pixels they vanish (``footprint`` metres per pixel) fade out."""
        out = np.zeros(np.shape(u), np.float32)
        amp = 1.0
        lam = wavelength
        for i in range(octaves):
            w = np.clip(lam / np.maximum(footprint, 1e-6) / 1.5 - 1.0, 0.0, 1.0)
            if np.any(w > 0):
                sc = _FEATURE_TEXELS / lam
                off = 37.3 * (i + 1) + salt * 91.7
                out += (amp * w) * self.sample(u * sc * aniso + off, v * sc + 1.61 * off)
            amp *= gain
            lam *= 0.5
        return out


def _line_coverage(x, half_width, footprint):
    """Fraction of a pixel (a box ``footprint`` wide centred at x) covered by |x| < half_width."""
    fp = np.maximum(footprint, 1e-6)
    overlap = np.minimum(x + 0.5 * fp, half_width) - np.maximum(x - 0.5 * fp, -half_width)
    return np.clip(overlap / fp, 0.0, 1.0).astype(np.float32)


def _periodic_coverage(x, period, duty, footprint):
    """Filtered square wave: 1 on [0, duty*period) of every period, box-filtered by footprint."""
    fp = np.maximum(footprint, 1e-6)

    def integ(t):  # integral of the square wave from 0 to t
        n = np.floor(t / period)
        r = t - n * period
        return n * duty * period + np.minimum(r, duty * period)

    return ((integ(x + 0.5 * fp) - integ(x - 0.5 * fp)) / fp).astype(np.float32)


def _mortar(x, period, width, footprint):
    """Coverage of thin joints every ``period`` (joint of ``width``), box-filtered."""
    return 1.0 - _periodic_coverage(x + width / 2, period, 1.0 - width / period, footprint)


class _Points(NamedTuple):
    """Surface points of one material: uv coordinates u, v (N,) and world coordinates x, y, z
    (N,) in metres, pixel footprint fp (N,) metres, object albedo base (N,3) linear, per-object
    random numbers orand (N,)."""

    u: np.ndarray
    v: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    fp: np.ndarray
    base: np.ndarray
    orand: np.ndarray


class Shader:
    """Colour of surface points from their material attributes, plus sky and lighting."""

    def __init__(self, style: "WorldStyle", seed: int):
        self.style = style
        self.noise = NoiseBank(seed)
        left, right = road_edges(style)
        lw = style.lane_width
        # lane markings: (lateral position, half width, dashed)
        marks = [(lw / 2, 0.06, False), (-(style.n_lanes - 0.5) * lw, 0.06, False)]
        for j in range(1, style.n_lanes):
            centre = j == style.n_lanes // 2
            marks.append((lw / 2 - j * lw, 0.06, not centre))
        self.marks = marks

    def albedo(self, mat, uv, X, footprint, base, objrand):
        """Linear albedo (N,3) of N surface points.

        mat (N,) material ids, uv (N,2) metres, X (N,3) world points, footprint (N,) metres
        per pixel, base (N,3) object albedo, objrand (N,) per-object random numbers. Each
        material's texture (the ``_TEXTURES`` table) colours its points; others keep ``base``.
        """
        out = base.astype(np.float32).copy()
        for m in np.unique(mat):
            texture = _TEXTURES.get(int(m))
            if texture is None:
                continue
            sel = np.flatnonzero(mat == m)
            p = _Points(u=uv[sel, 0], v=uv[sel, 1], x=X[sel, 0], y=X[sel, 1], z=X[sel, 2], fp=footprint[sel],
                        base=out[sel], orand=objrand[sel])
            out[sel] = texture(self, p, m)
        return out

    def _asphalt(self, p: "_Points", m) -> np.ndarray:
        """Road and catcher ground, textured in world x/z: grain, patches, cracks and tar
        seams; on the road also the lane markings and zebra crossings."""
        nz = self.noise
        gx, gz, fp = p.x, p.z, p.fp
        grain = nz.fbm(gx, gz, fp, 0.3, 5, 0.8)
        patch = nz.fbm(gx, gz, fp, 6.0, 3, 0.6, salt=3)
        col = p.base * np.clip(1.0 + 0.25 * grain + 0.12 * patch, 0.3, 2.0)[:, None]
        # cracks and tar seams: the zero set of a noise field, in some regions only
        cn = nz.fbm(gx, gz, fp, 1.5, 2, 0.4, salt=13)
        width = 0.05 + 0.5 * np.minimum(fp, 0.3)  # a filtered line stays ~a pixel wide
        crack = np.clip(1.0 - np.abs(cn) / width, 0.0, 1.0) * (0.05 / width)
        crack *= np.clip(2.0 * patch, 0.0, 1.0) * np.clip(0.25 / fp - 1.0, 0.0, 1.0)
        col = col * (1.0 - 0.75 * crack)[:, None]
        if m == M.ROAD:
            cov = self._marking_coverage(p.u, p.v, fp)
            wear = np.clip(0.85 + 0.15 * grain, 0.5, 1.0)
            col = col * (1 - cov)[:, None] + (0.7 * wear * cov)[:, None]
        return col

    def _marking_coverage(self, u, v, fp) -> np.ndarray:
        """(N,) share of each road point's footprint covered by paint: lane lines (dashed
        ones 3 m of every 9 m) and zebra stripes 4 m long across the road; u lateral, v arc
        length, fp footprint, all metres."""
        cov = np.zeros(len(u), np.float32)
        for lat, hw, dashed in self.marks:
            c = _line_coverage(u - lat, hw, fp)
            if dashed:
                c = c * _periodic_coverage(v, 9.0, 1.0 / 3.0, fp)
            cov = np.maximum(cov, c)
        if len(self.style.crossings):
            j = np.clip(np.searchsorted(self.style.crossings, v) - 1, 0, None)
            ds = v - self.style.crossings[j]
            along = _line_coverage(ds - 2.0, 2.0, fp)
            stripes = _periodic_coverage(u, 1.0, 0.5, fp)
            cov = np.maximum(cov, along * stripes)
        return cov

    def _kerb(self, p: "_Points", m) -> np.ndarray:
        """Kerb stones 1 m long with joints."""
        n = self.noise.fbm(p.u, p.v, p.fp, 0.2, 3)
        joint = _mortar(p.u, 1.0, 0.02, p.fp)
        return p.base * ((1.0 + 0.15 * n) * (1 - 0.5 * joint))[:, None]

    def _pavement(self, p: "_Points", m) -> np.ndarray:
        """Slabs of 0.5 m, each its own shade (faded out where smaller than 3 pixels)."""
        u, v, fp = p.u, p.v, p.fp
        slab = 0.5
        iu, iv = np.floor(u / slab), np.floor(v / slab)
        var = _hash01(iu, iv) - 0.5
        fade = np.clip(slab / fp / 3.0 - 1.0, 0.0, 1.0)
        n = self.noise.fbm(u, v, fp, 0.25, 4, 0.6)
        joint = np.maximum(_mortar(u, slab, 0.015, fp), _mortar(v, slab, 0.015, fp))
        f = (1.0 + 0.3 * var * fade + 0.2 * n) * (1 - 0.45 * joint)
        return p.base * f[:, None]

    def _grass(self, p: "_Points", m) -> np.ndarray:
        """Grass in world x/z, with dry patches."""
        nz = self.noise
        gx, gz = p.x, p.z
        n = nz.fbm(gx, gz, p.fp, 0.4, 5, 0.7, salt=5)
        lo = nz.fbm(gx, gz, p.fp, 4.0, 2, salt=6)
        dry = np.clip(0.5 + 0.4 * lo, 0, 1)[:, None]
        col = p.base * (1 - dry) + np.array([0.3, 0.26, 0.12], np.float32) * dry
        return col * np.clip(1.0 + 0.4 * n, 0.3, 2.0)[:, None]

    def _facade_points(self, p: "_Points", m) -> np.ndarray:
        """Facades: see :meth:`_facade`."""
        return self._facade(p.u, p.v, p.fp, p.base, p.orand)

    def _roof(self, p: "_Points", m) -> np.ndarray:
        """Tiles: rows of 0.3 m, staggered 0.25 m tiles."""
        u, v, fp = p.u, p.v, p.fp
        n = self.noise.fbm(u, v, fp, 0.3, 3)
        row = np.floor(v / 0.3)
        joint = np.maximum(_mortar(v, 0.3, 0.03, fp), _mortar(u + 0.125 * np.mod(row, 2), 0.25, 0.02, fp))
        var = (_hash01(np.floor((u + 0.125 * np.mod(row, 2)) / 0.25), row) - 0.5) * \
            np.clip(0.25 / fp / 2.0 - 1.0, 0.0, 1.0)
        return p.base * ((1.0 + 0.15 * n + 0.2 * var) * (1 - 0.4 * joint))[:, None]

    def _metal(self, p: "_Points", m) -> np.ndarray:
        """Poles and tyres: faint streaks along v."""
        n = self.noise.fbm(p.u * 0.2, p.v, p.fp, 0.3, 3, salt=p.orand)
        return p.base * (1.0 + 0.2 * n)[:, None]

    def _trunk(self, p: "_Points", m) -> np.ndarray:
        """Bark: noise stretched along the trunk."""
        n = self.noise.fbm(p.u, p.v * 0.25, p.fp, 0.08, 3, salt=p.orand)
        return p.base * (1.0 + 0.4 * n)[:, None]

    def _foliage(self, p: "_Points", m) -> np.ndarray:
        """Leaves: two noise fields in world coordinates (no seams on the crowns' uv)."""
        nz = self.noise
        x, y, z = p.x, p.y, p.z
        n = 0.5 * (nz.fbm(x + 0.6 * z, y, p.fp, 0.35, 4, 0.7, salt=8)
                   + nz.fbm(z - 0.6 * x, y, p.fp, 0.35, 4, 0.7, salt=9))
        return p.base * np.clip(1.0 + 0.6 * n, 0.2, 2.0)[:, None]

    def _car_body(self, p: "_Points", m) -> np.ndarray:
        """Paint with a hint of noise."""
        n = self.noise.fbm(p.u, p.v, p.fp, 0.3, 2, salt=p.orand)
        return p.base * (1.0 + 0.06 * n)[:, None]

    def _car_glass(self, p: "_Points", m) -> np.ndarray:
        """Dark bluish glass, lighter towards the top."""
        n = self.noise.fbm(p.u, p.v, p.fp, 0.6, 2, salt=p.orand)
        g = np.clip(0.04 + 0.04 * p.v + 0.012 * n, 0.02, 0.15)
        return np.stack([g, g * 1.05, g * 1.15], 1)

    def _sign(self, p: "_Points", m) -> np.ndarray:
        """Sign panel 0.7 m with a light border 0.06 m wide."""
        border = 1.0 - _periodic_coverage(p.u - 0.06, 0.7, 0.58 / 0.7, p.fp) * \
            _periodic_coverage(p.v - 0.06, 0.7, 0.58 / 0.7, p.fp)
        return p.base * (1 - border)[:, None] + 0.8 * border[:, None]

    def _facade(self, u, v, fp, base, orand):
        """Walls with bricks or plaster, floors of windows with per-window variation."""
        nz = self.noise
        floor_h = 2.9 + 0.5 * orand
        col_w = 2.0 + 1.5 * _hash01(np.floor(orand * 1e6))
        fx, fy = u / col_w, (v - 0.4) / floor_h
        iu, iv = np.floor(fx), np.floor(fy)
        ru, rv = fx - iu, fy - iv
        # window (anti-aliased rectangle inside each cell)
        px = fp / col_w
        py = fp / floor_h
        style_r = _hash01(np.floor(orand * 1e6), 7)
        ww = 0.35 + 0.3 * style_r            # window width / column width
        wh = 0.4 + 0.2 * _hash01(np.floor(orand * 1e6), 8)
        x0, y0 = 0.5 - ww / 2, 0.3
        win = _periodic_coverage(fx - x0, 1.0, ww, px) * _periodic_coverage(fy - y0, 1.0, wh, py)
        fw = 0.08  # frame: a slightly larger rectangle
        frame = _periodic_coverage(fx - x0 + fw * 0.5, 1.0, ww + fw, px) * \
            _periodic_coverage(fy - y0 + fw * 0.5, 1.0, wh + fw, py)
        frame = np.clip(frame - win, 0.0, 1.0)
        shop = (_hash01(np.floor(orand * 1e6), 9) < 0.4) & (v < floor_h + 0.4)
        shop_win = _periodic_coverage(u / 4.0 - 0.05, 1.0, 0.85, fp / 4.0) * _line_coverage(v - 1.6, 1.1, fp)
        ground = v < floor_h + 0.4
        # ground floor: a shop front, or windows over a sill (lower half of the cell blank)
        plain = (_periodic_coverage(fx - x0, 1.0, ww, px) * _line_coverage(v - 1.9, 0.7, fp))
        win = np.where(ground, np.where(shop, shop_win, plain), win)
        frame = np.where(ground & shop, 0.0, frame)
        win = win * (v > 0.5)
        brick = orand < 0.45
        # bricks: 0.25 x 0.075 m, every other row shifted
        row = np.floor(v / 0.075)
        bu = u + 0.125 * (np.mod(row, 2))
        mortar = np.maximum(_mortar(v, 0.075, 0.012, fp), _mortar(bu, 0.25, 0.012, fp))
        bvar = _hash01(np.floor(bu / 0.25), row) - 0.5
        bfade = np.clip(0.075 / fp / 2.0 - 1.0, 0.0, 1.0)
        wall_b = (1.0 + 0.25 * bvar * bfade) * (1 - 0.35 * mortar)
        plaster = 1.0 + 0.14 * nz.fbm(u, v, fp, 0.3, 5, 0.8, salt=orand * 10)
        grime = 1.0 + 0.15 * nz.fbm(u, v, fp, 3.0, 2, salt=orand * 10 + 1)
        wall = np.where(brick, wall_b, plaster) * grime
        wall = wall * (0.75 + 0.25 * np.clip(v / 1.5, 0, 1))  # darker near the ground
        glass = (0.05 + 0.12 * _hash01(iu, iv, np.floor(orand * 1e6)))
        glass = glass * (1.0 + 0.3 * ru - 0.2 * rv)
        gcol = np.stack([glass * 0.9, glass, glass * 1.1], 1)
        wcol = base * wall[:, None]
        wcol = wcol * (1 - frame)[:, None] + np.float32(0.7) * frame[:, None]
        return (wcol * (1 - win)[:, None] + gcol * win[:, None]).astype(np.float32)

    def shade(self, albedo, normal, sun_visible=None):
        """Lambertian shading, view-independent: albedo (N,3), unit normals (N,3) already
        turned towards the viewer, sun_visible (N,) bool (False = in a cast shadow) or None.
        Returns linear radiance (N,3)."""
        st = self.style
        nx, ny, nz = normal[:, 0], normal[:, 1], normal[:, 2]
        sx, sy, sz = (np.float32(c) for c in st.sun_dir)
        lam = np.maximum(nx * sx + ny * sy + nz * sz, 0.0)
        if sun_visible is not None:
            lam = lam * sun_visible
        sky = 0.5 - 0.5 * ny  # upward-facing surfaces see more sky (y is down)
        light = np.float32(st.ambient) * (0.6 + 0.4 * sky) + np.float32(st.sun_strength) * lam
        return albedo * light[:, None]

    def sky(self, dirs_world):
        """Sky radiance (N,3) for world ray directions (N,3): a gradient and soft clouds."""
        d = dirs_world / np.linalg.norm(dirs_world, axis=1, keepdims=True)
        up = np.clip(-d[:, 1], 0.0, 1.0)
        horizon = np.array([0.78, 0.84, 0.92], np.float32)
        col = horizon + (self.style.sky_tint.astype(np.float32) - horizon) * np.sqrt(up)[:, None]
        k = 1.0 / (up + 0.08)
        cu, cv = d[:, 0] * k, d[:, 2] * k
        cl = self.noise.fbm(cu * 20.0, cv * 20.0, np.full(len(d), 1e-4, np.float32), 8.0, 3, salt=11)
        cloud = np.clip(0.5 * cl, 0, 1)[:, None] * np.clip(up * 4, 0, 1)[:, None]
        return (col * (1 - cloud) + 0.95 * cloud).astype(np.float32)


# material id -> Shader method (points of that material, material id) -> linear albedo (N,3)
_TEXTURES = {M.ROAD: Shader._asphalt, M.GROUND: Shader._asphalt, M.KERB: Shader._kerb,
             M.PAVEMENT: Shader._pavement, M.GRASS: Shader._grass, M.FACADE: Shader._facade_points,
             M.ROOF: Shader._roof, M.POLE: Shader._metal, M.TYRE: Shader._metal, M.TRUNK: Shader._trunk,
             M.FOLIAGE: Shader._foliage, M.CAR_BODY: Shader._car_body, M.CAR_GLASS: Shader._car_glass,
             M.SIGN: Shader._sign}


_SRGB_LUT = (np.linspace(0.0, 1.0, 4096) ** (1.0 / 2.2) * 255.0 + 0.5).astype(np.uint8)


def to_srgb8(radiance: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """Linear radiance -> 8-bit sRGB-like (gamma 2.2, through a 4096-entry table)."""
    q = np.clip(radiance * np.float32(exposure * 4095.0), 0.0, 4095.0).astype(np.uint16)
    return _SRGB_LUT[q]
