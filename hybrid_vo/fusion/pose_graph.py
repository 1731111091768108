"""Pose-graph fusion of relative-pose streams on GTSAM (public API).

One Pose3 per frame (T_world_cam), a prior on the first, one BetweenFactorPose3 per relative
measurement from any source (L-VO, PnP, wheel odometry, ...) with its own 6x6 covariance and an
optional robust kernel. Batch Levenberg-Marquardt (:meth:`PoseGraph.optimize`), or with
``gnc_probability`` graduated non-convexity (GTSAM's GncLMOptimizer with a truncated least
squares loss: each factor ends in or out), or incremental iSAM2 (:meth:`PoseGraph.update`, one
call per new frame), and marginal covariances out.

Example::

    from hybrid_vo.fusion import PoseGraph
    g = PoseGraph()                               # pose 0 = identity, tight prior
    for k, (T, cov) in enumerate(stream_a):
        g.add_relative(k, k + 1, T, cov, source="pnp")
    for k, (T, cov) in enumerate(stream_b):
        g.add_relative(k, k + 1, T, cov, robust="huber", source="lvo")
    poses = g.optimize()                          # (N, 4, 4) T_world_cam
    covs = g.marginal_covariances()               # (N, 6, 6)

Covariance conventions (rotation first, GTSAM Pose3 order):
- ``cov_frame="first"`` (default, docs/conventions.md): the error (d_theta, d_t) of
  T_rel = inv(T_i) @ T_j with R_true = Exp(d_theta) R and t_true = t + d_t, both expressed in the
  axes of the first pose i. This is what a network regressing t and rotation angles in camera i
  predicts.
- ``cov_frame="local"``: GTSAM's own tangent of the measurement, T_true = T_rel @ Exp(xi), i.e.
  in the axes of the second pose j (BetweenFactor's error is Logmap(T_rel^-1 T_i^-1 T_j)).
The two differ by a rotation: xi = blockdiag(R^T, R^T) (d_theta, d_t)
(:func:`cov_first_to_local`). Marginals come out in GTSAM's local (body) tangent, or with
``frame="world"`` as (d_theta, d_t) of the pose in world axes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.geometry.se3 import accumulate, cov_first_to_local, cov_local_to_first

ROBUST_DEFAULT_K = {"huber": 3.0, "cauchy": 3.0}  # on the whitened 6-dof error norm


def _check_cov(cov: np.ndarray, what: str) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"{what}: covariance must be a finite 6x6 matrix, got {cov.shape}")
    cov = 0.5 * (cov + cov.T)
    if np.linalg.eigvalsh(cov).min() <= 0:
        raise ValueError(f"{what}: covariance is not positive definite")
    return cov


def _check_pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what}: pose must be a finite 4x4 matrix")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
        raise ValueError(f"{what}: rotation block is not a rotation")
    return T


@dataclass(frozen=True)
class FactorInfo:
    """Book-keeping of one relative factor (index in the GTSAM graph, endpoints, source)."""

    index: int
    i: int
    j: int
    source: str
    robust: str | None


class PoseGraph:
    """A pose graph over frames 0..N-1 (see the module docstring for conventions).

    first_pose: T_world_cam of frame 0 (identity when None); prior_sigmas: (rad, m) of its
    prior, or prior_cov: its full 6x6 covariance (GTSAM local tangent).

    gnc_probability: None for plain Levenberg-Marquardt in :meth:`optimize` (with each
    factor's own kernel), or p in (0, 1): :meth:`optimize` runs graduated non-convexity with a
    truncated least squares loss instead (Yang et al., RA-L 2020; GTSAM's GncLMOptimizer), a
    factor counting as an inlier while its whitened chi^2 is below the chi^2 quantile p of its
    dimension (the priors are known inliers; the factors' own kernels are dropped). It finds
    the consistent subset of the measurements where a kernel only shrinks an outlier's pull,
    so one wrong but confident factor cannot drag its pair (:attr:`inlier_weights`; the
    marginals leave the rejected factors out). Batch only: :meth:`update` refuses it.
    """

    def __init__(self, first_pose: np.ndarray | None = None,
                 prior_sigmas: tuple[float, float] = (1e-6, 1e-6),
                 prior_cov: np.ndarray | None = None, gnc_probability: float | None = None):
        import gtsam

        if gnc_probability is not None and not 0.0 < gnc_probability < 1.0:
            raise ValueError(f"gnc_probability must be in (0, 1) or None, got {gnc_probability!r}")
        self.gnc_probability = gnc_probability
        self.inlier_weights: np.ndarray | None = None  # (F,) per graph factor, after a GNC solve
        self._priors: list[int] = []

        self._g = gtsam
        self.graph = gtsam.NonlinearFactorGraph()
        self.initial = gtsam.Values()
        self.factors: list[FactorInfo] = []
        self._estimate: dict[int, np.ndarray] = {}
        self._isam = None
        self._pending_graph = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        self._last_result = None  # gtsam.Values of the last solve
        self._solved_graph = None  # the factors that solve used (GNC: its inliers)
        self._last_mode = None
        T0 = np.eye(4) if first_pose is None else _check_pose(first_pose, "first_pose")
        sr, st = prior_sigmas
        if prior_cov is None:
            prior_cov = np.diag([sr**2] * 3 + [st**2] * 3)
        self.add_prior(0, T0, prior_cov)

    # -- building -------------------------------------------------------------------------
    @property
    def n_poses(self) -> int:
        return len(self._estimate)

    def _insert(self, i: int, T: np.ndarray) -> None:
        if i not in self._estimate:
            self._estimate[i] = T
            p = self._g.Pose3(T)
            self.initial.insert(i, p)
            self._pending_values.insert(i, p)

    def _add(self, factor) -> int:
        self.graph.add(factor)
        self._pending_graph.add(factor)
        self._last_result = None
        self.inlier_weights, self._solved_graph = None, None  # of a graph that has changed
        return self.graph.size() - 1

    def add_prior(self, i: int, T: np.ndarray, cov: np.ndarray) -> int:
        """A prior on pose i (T_world_cam, covariance in GTSAM's local tangent)."""
        g = self._g
        T = _check_pose(T, f"prior on {i}")
        noise = g.noiseModel.Gaussian.Covariance(_check_cov(cov, f"prior on {i}"))
        self._insert(i, T)
        idx = self._add(g.PriorFactorPose3(i, g.Pose3(T), noise))
        self._priors.append(idx)
        return idx

    def add_relative(self, i: int, j: int, T_rel: np.ndarray, cov: np.ndarray, *,
                     robust: str | None = None, robust_k: float | None = None,
                     source: str = "pnp", cov_frame: str = "first") -> int:
        """Add a measurement T_rel = inv(T_i) @ T_j with 6x6 covariance ``cov``.

        robust: None, "huber" or "cauchy" (kernel on the whitened error norm, k from
        ``robust_k`` or :data:`ROBUST_DEFAULT_K`); cov_frame: "first" or "local" (module doc).
        Pose j gets the initial value T_i @ T_rel when it is new. Returns the factor index.
        """
        g = self._g
        if i not in self._estimate and j not in self._estimate:
            raise ValueError(f"add_relative({i}, {j}): neither pose is in the graph yet; "
                             "add measurements in order from pose 0")
        T_rel = _check_pose(T_rel, f"relative {i}->{j}")
        cov = _check_cov(cov, f"relative {i}->{j}")
        if cov_frame == "first":
            cov = cov_first_to_local(T_rel, cov)
        elif cov_frame != "local":
            raise ValueError(f"cov_frame must be 'first' or 'local', got {cov_frame!r}")
        noise = g.noiseModel.Gaussian.Covariance(0.5 * (cov + cov.T))
        if robust is not None:
            k = robust_k if robust_k is not None else ROBUST_DEFAULT_K.get(robust)
            if robust == "huber":
                kernel = g.noiseModel.mEstimator.Huber.Create(k)
            elif robust == "cauchy":
                kernel = g.noiseModel.mEstimator.Cauchy.Create(k)
            else:
                raise ValueError(f"robust must be None, 'huber' or 'cauchy', got {robust!r}")
            noise = g.noiseModel.Robust.Create(kernel, noise)
        if j not in self._estimate:
            self._insert(j, self._estimate[i] @ T_rel)
        elif i not in self._estimate:
            self._insert(i, self._estimate[j] @ np.linalg.inv(T_rel))
        idx = self._add(g.BetweenFactorPose3(i, j, g.Pose3(T_rel), noise))
        self.factors.append(FactorInfo(idx, i, j, source, robust))
        return idx

    # -- solving --------------------------------------------------------------------------
    def _check_contiguous(self) -> None:
        n = self.n_poses
        if sorted(self._estimate) != list(range(n)):
            missing = sorted(set(range(max(self._estimate) + 1)) - set(self._estimate))
            raise ValueError(f"poses {missing[:5]} have no measurement: the graph is not connected")

    def _values_to_array(self, values) -> np.ndarray:
        out = np.stack([values.atPose3(i).matrix() for i in range(self.n_poses)])
        for i in range(self.n_poses):
            self._estimate[i] = out[i]
        return out

    def optimize(self, max_iterations: int = 100, relative_error_tol: float = 1e-10) -> np.ndarray:
        """Batch Levenberg-Marquardt over all factors, or graduated non-convexity with
        ``gnc_probability`` (class docstring) -> (N, 4, 4) T_world_cam."""
        g = self._g
        self._check_contiguous()
        params = g.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        params.setRelativeErrorTol(relative_error_tol)
        params.setAbsoluteErrorTol(1e-12)
        init = g.Values()
        for i in range(self.n_poses):
            init.insert(i, g.Pose3(self._estimate[i]))
        if self.gnc_probability is None:
            result = g.LevenbergMarquardtOptimizer(self.graph, init, params).optimize()
            self._solved_graph, self.inlier_weights = self.graph, None
        else:
            result = self._optimize_gnc(init, params)
        self._last_result, self._last_mode = result, "batch"
        return self._values_to_array(result)

    def _optimize_gnc(self, init, params):
        """GNC-TLS from ``init``. Where the inliers would leave poses unconnected (every
        measurement of a pair rejected), the factor across each such gap that agrees best with
        the solution becomes a known inlier and GNC runs again, until the inliers connect every
        pose: the solution never rests on the damping alone, nor on an average of outliers.
        The factors' own kernels are dropped (GTSAM's GNC solves them as Gaussians), and so
        are they in the marginals' graph of inliers."""
        g = self._g
        known = set(self._priors)
        for _ in range(len(self.factors) + 1):   # each round adds a known inlier: it ends
            gp = g.GncLMParams(params)
            gp.setLossType(g.GncLossType.TLS)
            gp.setKnownInliers(sorted(known))
            opt = g.GncLMOptimizer(self.graph, init, gp)
            opt.setInlierCostThresholdsAtProbability(self.gnc_probability)
            result = opt.optimize()
            w = np.asarray(opt.getWeights(), float)
            bridges = self._gap_factors(w > 0.5)
            if not bridges:
                break
            best: dict[tuple[int, int], tuple[float, int]] = {}
            for gap, k in bridges:
                err = self._gaussian(k).error(result)
                if gap not in best or err < best[gap][0]:
                    best[gap] = (err, k)
            known |= {k for _, k in best.values()}
        self.inlier_weights = w
        kept = g.NonlinearFactorGraph()
        for k in np.flatnonzero(w > 0.5):
            kept.add(self._gaussian(int(k)))
        self._solved_graph = kept
        return result

    def _gaussian(self, k: int):
        """Graph factor k with its robust kernel (if any) removed."""
        f = self.graph.at(k)
        noise = f.noiseModel()
        return f.cloneWithNewNoiseModel(noise.noise()) if isinstance(noise, self._g.noiseModel.Robust) else f

    def _gap_factors(self, inlier: np.ndarray) -> list[tuple[tuple[int, int], int]]:
        """The relative factors that join the components of the inlier graph, as ((root a,
        root b), factor index) with a < b naming the two components (empty when connected)."""
        parent = list(range(self.n_poses))

        def root(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for f in self.factors:
            if inlier[f.index]:
                parent[root(f.i)] = root(f.j)
        out = []
        for f in self.factors:
            a, b = root(f.i), root(f.j)
            if a != b:
                out.append(((min(a, b), max(a, b)), f.index))
        return out

    def rejected(self, source: str | None = None) -> list[FactorInfo]:
        """The relative factors (optionally of one source) the last GNC solve left out."""
        if self.inlier_weights is None:
            return []
        return [f for f in self.factors if self.inlier_weights[f.index] <= 0.5
                and (source is None or f.source == source)]

    def update(self, extra_iterations: int = 0) -> np.ndarray:
        """Incremental iSAM2: add the factors and poses new since the last call, relinearise,
        and return the current estimate (N, 4, 4). Call it once per new frame online."""
        g = self._g
        if self.gnc_probability is not None:
            raise ValueError("graduated non-convexity (gnc_probability) is batch only: use optimize()")
        if self._isam is None:
            params = g.ISAM2Params()
            params.setRelinearizeThreshold(1e-3)
            params.relinearizeSkip = 1
            self._isam = g.ISAM2(params)
        self._isam.update(self._pending_graph, self._pending_values)
        for _ in range(extra_iterations):
            self._isam.update()
        self._pending_graph = g.NonlinearFactorGraph()
        self._pending_values = g.Values()
        result = self._isam.calculateEstimate()
        self._last_result, self._last_mode = result, "isam2"
        return self._values_to_array(result)

    def marginal_covariances(self, frame: str = "local") -> np.ndarray:
        """(N, 6, 6) marginal covariance of each pose at the last solution (solves first when
        needed). frame "local": GTSAM's body tangent (T_true = T Exp(xi)); "world":
        (d_theta, d_t) in world axes (R_true = Exp(d_theta) R, t_true = t + d_t)."""
        g = self._g
        if self._last_result is None:
            self.optimize()
        if self._last_mode == "isam2":
            covs = [self._isam.marginalCovariance(i) for i in range(self.n_poses)]
        else:
            m = g.Marginals(self._solved_graph, self._last_result)
            covs = [m.marginalCovariance(i) for i in range(self.n_poses)]
        covs = np.stack(covs)
        if frame == "world":
            covs = np.stack([cov_local_to_first(self._estimate[i], c) for i, c in enumerate(covs)])
        elif frame != "local":
            raise ValueError(f"frame must be 'local' or 'world', got {frame!r}")
        return covs

    def factor_errors(self, source: str | None = None) -> np.ndarray:
        """Whitened squared error (chi^2, Gaussian part) of each relative factor at the
        current estimate, optionally of one source only; large values flag outliers."""
        vals = self._last_result if self._last_result is not None else self.initial
        out = []
        for f in self.factors:
            if source is not None and f.source != source:
                continue
            fac = self.graph.at(f.index)
            e = fac.unwhitenedError(vals)
            noise = fac.noiseModel()
            if f.robust is not None:
                noise = noise.noise()
            w = noise.whiten(e)
            out.append(float(w @ w))
        return np.asarray(out)


def chain_poses(rel: np.ndarray, T0: np.ndarray | None = None) -> np.ndarray:
    """Dead reckoning of (M, 4, 4) relative motions -> (M+1, 4, 4) poses (no fusion)."""
    return accumulate(rel, T0)
