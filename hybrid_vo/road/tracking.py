"""The road over the pairs: the tracked normal (camera pitch and roll over the road) and, for
an input with a steady unit, the tracked log height, which gate each pair's fit and turn it
into a :class:`RoadScale`.

- :class:`RoadTracker`: a fit whose normal jumps by more than ``max_normal_jump_deg`` from the
  tracked one is flagged "normal_jump" (a run of ``relock_frames`` agreeing jumps re-locks);
  with ``track_height`` the log height is tracked as well ("height_jump"). With
  ``height_from="tracked_normal"`` the pair's height is the Huber location of the inliers'
  distances along the tracked normal, so one pair's noisy tilt (1 degree moves a height
  extrapolated from 15 m ahead by 15 %) does not reach the scale.
- :class:`RoadNormalFilter`: a Kalman filter on the normal from the homography's free-normal fits.

Both hold their whole state in public fields, with ``state_dict()`` / ``load_state_dict()``
(JSON-able), so a resumed run goes on exactly as an uninterrupted one.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from hybrid_vo.config import validate
from hybrid_vo.road.config import RoadConfig
from hybrid_vo.road.normal import angle_deg, normal_from_pitch, pitch_of, tangent_basis
from hybrid_vo.road.plane import RoadPlane, fit_road_plane, robust_height


@dataclass(frozen=True)
class RoadScale:
    """The road cue of one pair: ``scale`` = camera_height_m / height (NaN unless ok), its
    variance ``var``, the normal (3,) and height (input units) used, and the fit's figures."""

    scale: float
    var: float
    ok: bool
    status: str
    normal: np.ndarray
    height: float
    n_inliers: int
    coverage: float = float("nan")
    bend_deg: float = float("nan")

    @property
    def rel_std(self) -> float:
        """Relative standard deviation of the scale."""
        return float(np.sqrt(self.var) / self.scale) if self.ok and self.scale > 0 else float("inf")


@dataclass
class RoadTracker:
    """Tracks the road normal (camera pitch and roll) and, with ``track_height``, the log
    height in the points' unit over the pairs of one input, and turns each pair's points into
    a :class:`RoadScale`. One tracker per input: the learned depth's unit is steady enough to
    track its height; a two-view cue's height is camera height / metric step, so tracking it
    gates the step against the speed (:func:`two_view_tracker`)."""

    cfg: RoadConfig = field(default_factory=RoadConfig)
    track_height: bool = False
    normal: np.ndarray | None = None       # tracked normal (3,), prior pitch until a fit
    var_normal: float = 0.0                # rad^2, variance of the tracked normal per axis
    log_height: float | None = None
    n_accepted: int = 0
    mean_sq_dev: float | None = None       # rad^2, running mean of the fits' squared deviation
    pending_normals: list = field(default_factory=list)       # jumps waiting to re-lock
    pending_log_heights: list = field(default_factory=list)

    def __post_init__(self):
        validate(self.cfg, "road.fit")
        if self.normal is None:
            self.normal = normal_from_pitch(self.cfg.pitch_rad)
            self.var_normal = np.radians(self.cfg.normal_prior_std_deg) ** 2
        if self.mean_sq_dev is None:
            self.mean_sq_dev = self.var_normal

    @property
    def pitch(self) -> float:
        return pitch_of(self.normal)

    def state_dict(self) -> dict:
        """The tracked state, JSON-able (the settings are the run's config, not state)."""
        return {"normal": _floats(self.normal), "var_normal": float(self.var_normal),
                "log_height": None if self.log_height is None else float(self.log_height),
                "n_accepted": int(self.n_accepted), "mean_sq_dev": float(self.mean_sq_dev),
                "pending_normals": [_floats(n) for n in self.pending_normals],
                "pending_log_heights": [float(h) for h in self.pending_log_heights]}

    def load_state_dict(self, state: dict) -> None:
        """Put a :meth:`state_dict` back."""
        self.normal = np.asarray(state["normal"], float)
        self.var_normal = float(state["var_normal"])
        self.log_height = None if state["log_height"] is None else float(state["log_height"])
        self.n_accepted = int(state["n_accepted"])
        self.mean_sq_dev = float(state["mean_sq_dev"])
        self.pending_normals = [np.asarray(n, float) for n in state["pending_normals"]]
        self.pending_log_heights = [float(h) for h in state["pending_log_heights"]]

    def _gain(self) -> float:
        return max(self.cfg.tracker_gain, 1.0 / (self.n_accepted + 1))

    def step(self, X: np.ndarray, weights: np.ndarray | None = None,
             cells: np.ndarray | None = None, n_cells: int = 0) -> RoadScale:
        """Fit the road of one pair's points X (N, 3) (weights, cells: see
        :func:`fit_road_plane`), gate it against the tracked state, update the state and
        return the pair's :class:`RoadScale`."""
        plane = fit_road_plane(X, self.normal, self.cfg, weights, cells, n_cells)
        return self.update(plane, X, weights)

    def update(self, plane: RoadPlane, X: np.ndarray | None = None,
               weights: np.ndarray | None = None, gate_normal: bool = True) -> RoadScale:
        """Gate a fitted plane against the tracked state, update the state and return the
        pair's :class:`RoadScale`. Without the points X the plane's own height is used
        (:func:`fit_road_homography`'s planes carry no points). ``gate_normal=False``: the
        plane's normal was given, not fitted (the homography along another tracker's normal):
        it is taken as it is, without the jump gate."""
        if not plane.ok:
            return _flagged(plane, plane.status, plane.height)
        if not gate_normal:
            self.normal = np.asarray(plane.normal, float).copy()
        if not self._normal_gate(plane.normal):
            return _flagged(plane, "normal_jump", plane.height)
        g = self._gain()
        n_new = (1.0 - g) * self.normal + g * plane.normal
        n_new /= np.linalg.norm(n_new)
        dev = np.radians(angle_deg(plane.normal, self.normal))
        dev2 = dev**2 if self.n_accepted == 0 else (1 - g) * self.mean_sq_dev + g * dev**2
        # variance of the tracked normal: the fits' spread (per axis, half of the squared
        # angle) averaged over about (2 - g) / g fits
        var_n = max(0.5 * dev2 * g / (2.0 - g), np.radians(0.05) ** 2)
        h, var_h = self._height(plane, X, weights, n_new, var_n)
        if not h > 0:
            return _flagged(plane, "too_few_points", h)
        log_h = self.log_height
        if self.track_height:
            log_h = self._gated_log_height(h, g)
            if log_h is None:
                return _flagged(plane, "height_jump", h)
        # commit the state only for an accepted pair
        self.normal, self.mean_sq_dev, self.var_normal, self.log_height = n_new, dev2, var_n, log_h
        self.n_accepted += 1
        scale = self.cfg.camera_height_m / h
        var = max(scale**2 * var_h / h**2, (self.cfg.min_rel_std * scale) ** 2)
        return RoadScale(float(scale), float(var), True, "ok", self.normal.copy(), float(h),
                         plane.n_inliers, plane.coverage, plane.bend_deg)

    def _normal_gate(self, normal: np.ndarray) -> bool:
        """False for a normal that jumps from the tracked one (kept pending); a run of
        ``relock_frames`` agreeing jumps re-locks the tracker on their mean (True)."""
        cfg = self.cfg
        if self.n_accepted > 0 and angle_deg(normal, self.normal) > cfg.max_normal_jump_deg:
            self.pending_normals.append(normal)
            pend = self.pending_normals[-cfg.relock_frames:]
            agree = len(pend) >= cfg.relock_frames and all(
                angle_deg(a, pend[-1]) <= cfg.max_normal_jump_deg for a in pend)
            if not agree:
                return False
            m = np.mean(pend, axis=0)
            self.normal, self.n_accepted, self.log_height = m / np.linalg.norm(m), 0, None
        self.pending_normals.clear()
        return True

    def _height(self, plane: RoadPlane, X: np.ndarray | None, weights: np.ndarray | None,
                normal: np.ndarray, var_normal: float) -> tuple[float, float]:
        """The pair's height and its variance: along the tracked ``normal`` through the
        plane's inlier points (``height_from="tracked_normal"`` with points), else the plane's."""
        if self.cfg.height_from != "tracked_normal" or X is None:
            return plane.height, plane.var_height
        Xi = np.asarray(X, float)[plane.inliers]
        w = None if weights is None else np.asarray(weights, float)[plane.inliers]
        h, var_h, _ = robust_height(Xi, normal, w, self.cfg.huber_rel)
        # the normal's uncertainty tilts the plane about the camera: lever = distance ahead
        lever = float(np.median(Xi @ tangent_basis(normal)[2]))
        return h, var_h + lever**2 * var_normal

    def _gated_log_height(self, h: float, g: float) -> float | None:
        """The tracked log height updated by the pair's height ``h`` with gain ``g``; None for a
        jump (kept pending; a run of ``relock_frames`` agreeing jumps re-locks)."""
        cfg, log_h, lh = self.cfg, self.log_height, float(np.log(h))
        if log_h is not None and abs(lh - log_h) > cfg.max_height_jump:
            self.pending_log_heights.append(lh)
            pend = self.pending_log_heights[-cfg.relock_frames:]
            if len(pend) < cfg.relock_frames or np.ptp(pend) > cfg.max_height_jump:
                return None
            log_h = float(np.mean(pend))   # the unit moved for good: re-lock
        self.pending_log_heights.clear()
        return lh if log_h is None else (1 - g) * log_h + g * lh


def _flagged(plane: RoadPlane, status: str, h: float = float("nan")) -> RoadScale:
    """The :class:`RoadScale` of a pair the tracker refuses."""
    nan = float("nan")
    return RoadScale(nan, nan, False, status, plane.normal, h, plane.n_inliers, plane.coverage, plane.bend_deg)


@dataclass
class RoadNormalFilter:
    """A Kalman filter on the road normal from the road homography's own free-normal fits, so
    the homography's length does not take the learned depth's pitch (``normal_from =
    "homography"``).

    State: the unit normal (3,) and the (2, 2) covariance (rad^2) of its two tilt angles, about
    the camera's x axis (pitch) and about the road's forward axis (roll), in the tangent frame
    of :func:`_basis`. One pair's fit is weak at 320x96 (the pitch moves the road's flow by a
    term that is nearly uniform over the region), so the filter averages them over the pairs:
    :meth:`predict` adds the random walk ``normal_process_std_deg`` per pair, :meth:`update`
    takes a fit whose innovation passes the ``normal_gate_chi2`` gate. The sensitivity that
    makes this worth it: at 320x96 on KITTI a 1 degree pitch error moves the homography's
    length by about 10 % (the road region spans 0.08-0.26 in normalised image rows)."""

    cfg: RoadConfig = field(default_factory=RoadConfig)
    normal: np.ndarray | None = None
    cov: np.ndarray | None = None
    n_updates: int = 0
    n_rejected: int = 0

    def __post_init__(self):
        validate(self.cfg, "road.fit")
        if self.normal is None:
            self.normal = normal_from_pitch(self.cfg.pitch_rad)
        if self.cov is None:
            self.cov = np.eye(2) * np.radians(self.cfg.normal_prior_std_deg) ** 2

    @property
    def pitch(self) -> float:
        return pitch_of(self.normal)

    def state_dict(self) -> dict:
        """The filter's state, JSON-able."""
        return {"normal": _floats(self.normal), "cov": [_floats(r) for r in self.cov],
                "n_updates": int(self.n_updates), "n_rejected": int(self.n_rejected)}

    def load_state_dict(self, state: dict) -> None:
        """Put a :meth:`state_dict` back."""
        self.normal = np.asarray(state["normal"], float)
        self.cov = np.asarray(state["cov"], float)
        self.n_updates, self.n_rejected = int(state["n_updates"]), int(state["n_rejected"])

    def predict(self) -> None:
        """One pair's random walk of the normal (the car's pitch on its springs, the road's slope)."""
        self.cov = self.cov + np.eye(2) * np.radians(self.cfg.normal_process_std_deg) ** 2

    def update(self, m: np.ndarray, cov_m: np.ndarray) -> bool:
        """Take one pair's free fit m = s n / h (3,) with its covariance (3, 3); False (state
        unchanged) when it is not finite, points up, or fails the innovation gate."""
        m, cov_m = np.asarray(m, float).reshape(3), np.asarray(cov_m, float).reshape(3, 3)
        nm = float(np.linalg.norm(m))
        if not (nm > 0 and np.all(np.isfinite(m)) and np.all(np.isfinite(cov_m))):
            self.n_rejected += 1
            return False
        u = m / nm
        B = tangent_basis(self.normal)[[0, 2]]                       # (2, 3): tangent axes e_x, e_z
        d = B @ u                                             # the fit's tilt offset (rad)
        J = B @ (np.eye(3) - np.outer(u, u)) / nm             # d(B u) / dm
        S = self.cov + J @ cov_m @ J.T
        try:
            chi2 = float(d @ np.linalg.solve(S, d))
        except np.linalg.LinAlgError:
            chi2 = float("inf")
        if u @ self.normal <= 0 or not chi2 <= self.cfg.normal_gate_chi2:
            self.n_rejected += 1
            return False
        K = self.cov @ np.linalg.inv(S)
        n = self.normal + B.T @ (K @ d)
        self.normal = n / np.linalg.norm(n)
        P = (np.eye(2) - K) @ self.cov
        self.cov = 0.5 * (P + P.T)
        self.n_updates += 1
        return True


def two_view_tracker(cfg: RoadConfig) -> RoadTracker:
    """The tracker of a two-view cue: its height (camera height over the metric step) is
    tracked and gated with ``max_step_jump`` ("height_jump": the step left the speed)."""
    return RoadTracker(replace(cfg, max_height_jump=cfg.max_step_jump), track_height=True)


def _floats(a) -> list:
    return [float(x) for x in np.asarray(a, float).reshape(-1)]
