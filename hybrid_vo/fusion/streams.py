"""Fusing the odometry streams: their fusion-time covariances, L-VO's alignment to PnP, and
one graph builder that serves batch (Levenberg-Marquardt at the end) and online (iSAM2 after
every pair) alike.

    fusion = StreamFusion(cfg.fusion, scales, n_pairs, T0)
    for k in range(n_pairs):
        fusion.add_pair(res, k)       # stride-1 factors of pair k (or a constant-velocity one)
        fusion.add_skips(res, k)      # stride-s factors ending at frame k + 1
        fusion.graph.update()         # online; batch: fusion.graph.optimize() once at the end

Batch :func:`fuse` adds all stride-1 factors first and then the skip factors (the order the
batch graph always had); the factors themselves, and L-VO's causal alignment, are the same.
Streams are read from :class:`~hybrid_vo.odometry.results.StreamResults`.
"""
from __future__ import annotations

import dataclasses
import logging

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.fusion.bias import OnlineAlignment, align_to_reference, road_anchor_at, road_log_ratios
from hybrid_vo.fusion.consistency import factor_nees, relative_of, windowed_inflation
from hybrid_vo.fusion.pose_graph import PoseGraph
from hybrid_vo.geometry.se3 import accumulate
from hybrid_vo.streams import skip_stride

log = logging.getLogger(__name__)

# pure-PnP mode with learned depth: synthetic 00, median block NEES / 2.37 (FusionConfig)
LEARNED_PNP_COV_SCALE = (4.2, 7.7)
# stride-s skip factors with learned depth: synthetic 00+02 (FusionConfig.skip_trans_scale)
LEARNED_SKIP_TRANS_SCALE = 100.0
LVO_ALIGN_MODES = ("none", "scale", "scale_rotation")


# -- covariances --------------------------------------------------------------------------
def stream_cov_scales(cfg, depth_kind: str, pnp_method: str = "auto") -> dict:
    """{stream: (rot, trans) variance multipliers} used when fusing (skip streams share pnp's,
    as "pnp_skip", with FusionConfig.skip_trans_scale on the translation). The essential /
    auto PnP modes are calibrated with learned depth in PnPConfig itself; the pure PnP mode
    with learned depth gets LEARNED_PNP_COV_SCALE."""
    p = tuple(cfg.pnp_cov_scale)
    if min(p) <= 0:
        p = LEARNED_PNP_COV_SCALE if depth_kind == "learned" and pnp_method == "pnp" else (1.0, 1.0)
    pnp = tuple(float(x) for x in p)
    skip_t = float(cfg.skip_trans_scale)
    if skip_t <= 0:
        skip_t = LEARNED_SKIP_TRANS_SCALE if depth_kind == "learned" else 1.0
    return {"pnp": pnp, "pnp_skip": (pnp[0], pnp[1] * skip_t),
            "lvo": tuple(float(x) for x in cfg.lvo_cov_scale),
            "road": tuple(float(x) for x in cfg.road_cov_scale)}


def scale_cov(cov: np.ndarray, scale) -> np.ndarray:
    """cov (..., 6, 6) with its rotation / translation blocks scaled by (rot, trans) variance
    multipliers (correlations kept)."""
    d = np.sqrt(np.r_[[scale[0]] * 3, [scale[1]] * 3])
    return np.asarray(cov) * d[:, None] * d[None, :]


def cov_scale_of(scales: dict, name: str):
    """The (rot, trans) multipliers of stream ``name`` in :func:`stream_cov_scales`'s dict."""
    if name.startswith("pnp_s"):
        return scales.get("pnp_skip", scales.get("pnp", (1.0, 1.0)))
    return scales.get("pnp" if name.startswith("pnp") else name, (1.0, 1.0))


def fallback_cov(cfg) -> np.ndarray:
    """(6, 6) covariance of the constant-velocity factor of a pair no stream measured."""
    return np.diag([cfg.fallback_sigma_rot**2] * 3 + [cfg.fallback_sigma_trans**2] * 3)


def robust_kernel(cfg) -> str | None:
    """The robust kernel name PoseGraph takes per factor: None for "none" and for "gnc" in
    batch mode, whose outlier rejection is the solver's (:func:`gnc_probability`); "huber"
    for "gnc" in isam2 mode, which cannot re-solve the whole graph at every frame."""
    if cfg.robust == "gnc":
        return "huber" if cfg.mode == "isam2" else None
    return None if cfg.robust in ("none", "", None) else cfg.robust


def gnc_probability(cfg) -> float | None:
    """The inlier probability of PoseGraph's graduated non-convexity for robust "gnc" in batch
    mode, else None."""
    return float(cfg.gnc_probability) if cfg.robust == "gnc" and cfg.mode == "batch" else None


# -- one stream alone ------------------------------------------------------------------------
def dead_reckon(T: np.ndarray, ok: np.ndarray, T0: np.ndarray | None = None,
                still: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Chain one stream's relative poses; a failed pair repeats the last good motion
    (constant velocity; identity before the first), a pair in ``still`` (M,) bool (a
    standstill the stream skipped) is the identity. Returns (poses, number of fallbacks)."""
    rel = np.array(T, dtype=float)
    last = np.eye(4)
    n_fb = 0
    for k in range(len(rel)):
        if ok[k]:
            last = rel[k]
        elif still is not None and still[k]:
            rel[k] = np.eye(4)
        else:
            rel[k] = last
            n_fb += 1
    return accumulate(rel, T0), n_fb


def tightest_motion(measured: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The motion (4, 4) of the (T, cov) measurement with the smallest translation covariance
    (trace): the constant-velocity guess a following pair without any measurement repeats,
    in batch and online fusion alike."""
    return min(measured, key=lambda m: float(np.trace(m[1][3:, 3:])))[0]


# -- L-VO's alignment to PnP ------------------------------------------------------------------
def lvo_align_settings(cfg) -> dict | None:
    """The alignment settings (window, rotation) FusionConfig.lvo_align asks for, or None for
    "none" (hybrid_vo.fusion.bias)."""
    if cfg.lvo_align not in LVO_ALIGN_MODES or int(cfg.lvo_align_window) < 1:
        raise InputError(f"fusion.lvo_align must be one of {', '.join(LVO_ALIGN_MODES)} with "
                         f"lvo_align_window >= 1, got {cfg.lvo_align!r} and "
                         f"{cfg.lvo_align_window!r}")
    if cfg.lvo_align == "none":
        return None
    return {"window": int(cfg.lvo_align_window), "rotation": cfg.lvo_align == "scale_rotation"}


def lvo_aligner(cfg, n_pairs: int):
    """The :class:`~hybrid_vo.fusion.bias.OnlineAlignment` of L-VO to PnP that
    FusionConfig.lvo_align asks for, or None for "none"."""
    settings = lvo_align_settings(cfg)
    return None if settings is None else OnlineAlignment(n_pairs, **settings)


def align_lvo(res, cfg, n_pairs: int):
    """``res`` with the L-VO stream of the first n_pairs aligned to the PnP stream
    (FusionConfig.lvo_align); ``res`` itself when there is nothing to align. The stored
    stream results are not changed."""
    settings = lvo_align_settings(cfg)
    if (settings is None or "lvo" not in cfg.streams or "lvo" not in res.T or "pnp" not in res.T
            or n_pairs == 0):
        return res
    n = n_pairs
    out = dataclasses.replace(res, T=dict(res.T), cov=dict(res.cov))
    out.T["lvo"], out.cov["lvo"] = res.T["lvo"].copy(), res.cov["lvo"].copy()
    out.T["lvo"][:n], out.cov["lvo"][:n], _ = align_to_reference(
        res.T["lvo"][:n], res.ok["lvo"][:n], res.T["pnp"][:n], res.ok["pnp"][:n], res.cov["lvo"][:n],
        **settings)
    return out


# -- the graph ----------------------------------------------------------------------------------
class StreamFusion:
    """The pose graph of the streams in ``cfg.streams``, built pair by pair.

    cfg: FusionConfig; scales: :func:`stream_cov_scales`; n_pairs: pairs of the run; T0:
    (4, 4) first pose or None. ``graph`` is a :class:`~hybrid_vo.fusion.pose_graph.PoseGraph`
    (``optimize()`` for batch, ``update()`` for iSAM2); ``fallbacks`` counts the pairs that
    got a constant-velocity factor.
    """

    def __init__(self, cfg, scales: dict | None, n_pairs: int, T0: np.ndarray | None = None,
                 inflation: dict | None = None):
        self.cfg = cfg
        self.scales = scales or {}
        # {(source, i): variance multiplier} from the consistency check (:func:`fuse`)
        self.inflation = inflation or {}
        # (source, i, j, T, cov) of every measurement factor as it entered the graph
        self.added: list[tuple[str, int, int, np.ndarray, np.ndarray]] = []
        self._anchor: dict[int, float] = {}  # pair -> PnP translation multiplier (road anchor)
        self.robust = robust_kernel(cfg)
        self.aligner = lvo_aligner(cfg, n_pairs) if "lvo" in cfg.streams else None
        self.graph = PoseGraph(first_pose=T0, gnc_probability=gnc_probability(cfg))
        if cfg.robust == "gnc" and cfg.mode == "isam2":
            log.info("hybrid-vo: fusion.robust gnc is batch only; the online (isam2) graph uses "
                     "a Huber kernel")
        self.last = np.eye(4)  # the motion a pair without any measurement repeats
        self.fallbacks = 0

    def anchor_scale(self, res, k: int) -> float:
        """PnP's translation multiplier for pair k from the road anchor (1 when off or without
        the road's lengths), from the pairs before k only."""
        road = getattr(res, "aux", {}).get("road_length")
        if self.cfg.road_anchor_window <= 0 or road is None or "pnp" not in res.T:
            return 1.0
        if k not in self._anchor:
            w = self.cfg.road_anchor_window
            lo = max(0, k - w)
            lr = road_log_ratios(road[lo:k], res.T["pnp"][lo:k], res.ok["pnp"][lo:k])
            self._anchor[k] = road_anchor_at(lr, len(lr), w, self.cfg.road_anchor_gate,
                                             self.cfg.road_anchor_min_pairs)
        return self._anchor[k]

    @property
    def anchor_scales(self) -> dict[int, float]:
        """{pair: PnP translation multiplier} of the pairs added so far."""
        return dict(self._anchor)

    def _add(self, i: int, j: int, T: np.ndarray, cov: np.ndarray, source: str, res=None) -> None:
        if res is not None and (source == "pnp" or source.startswith("pnp_s")):
            s = self.anchor_scale(res, i)
            if s != 1.0:
                from hybrid_vo.fusion.bias import scale_translation

                T, cov = scale_translation(T, cov, s)
        cov = scale_cov(cov, cov_scale_of(self.scales, source)) * self.inflation.get((source, i), 1.0)
        self.graph.add_relative(i, j, T, cov, robust=self.robust, source=source)
        self.added.append((source, i, j, T, cov))

    def add_pair(self, res, k: int) -> None:
        """The stride-1 factors of pair k (L-VO aligned from the pairs before k), or a
        constant-velocity factor with the fallback covariance when no stream measured it."""
        measured = []
        align = self.aligner is not None and "lvo" in res.T and "pnp" in res.T
        for s in self.cfg.streams:
            if s in res.ok and res.ok[s][k]:
                T_s, cov_s = res.T[s][k], res.cov[s][k]
                if s == "lvo" and align:
                    T_s, cov_s, _ = self.aligner.correct(k, T_s, cov_s)
                self._add(k, k + 1, T_s, cov_s, s, res)
                measured.append((T_s, cov_s))
        if align:
            self.aligner.record(k, res.T["lvo"][k], res.ok["lvo"][k], res.T["pnp"][k], res.ok["pnp"][k])
        if measured:
            self.last = tightest_motion(measured)
        else:
            self.graph.add_relative(k, k + 1, self.last, fallback_cov(self.cfg), source="fallback")
            self.fallbacks += 1

    def skip_streams(self, res) -> list[tuple[str, int]]:
        """[(name, stride)] of the skip streams in ``res`` that enter the graph."""
        if "pnp" not in self.cfg.streams:
            return []
        return [(n, skip_stride(n)) for n in res.T if skip_stride(n) is not None]

    def add_skip(self, res, name: str, i: int, stride: int) -> None:
        """The factor i -> i + stride of skip stream ``name`` when it succeeded."""
        if i >= 0 and res.ok[name][i]:
            self._add(i, i + stride, res.T[name][i], res.cov[name][i], name, res)

    def add_skips(self, res, k: int) -> None:
        """Every skip factor that ends at frame k + 1."""
        for name, stride in self.skip_streams(res):
            self.add_skip(res, name, k + 1 - stride, stride)

    def add_pairs(self, res, n_pairs: int) -> None:
        """Pairs 0..n_pairs-1 in batch order: all stride-1 factors, then each skip stream's."""
        for k in range(n_pairs):
            self.add_pair(res, k)
        for name, stride in self.skip_streams(res):
            for i in range(max(0, n_pairs + 1 - stride)):
                self.add_skip(res, name, i, stride)


def fuse(res, cfg, T0: np.ndarray | None = None, n_pairs: int | None = None,
         scales: dict | None = None, check: dict | None = None):
    """Batch pose graph over the first ``n_pairs`` pairs (default: those done) ->
    (:class:`~hybrid_vo.fusion.pose_graph.PoseGraph`, number of constant-velocity fallbacks).

    With ``cfg.consistency_window`` > 0 the graph is solved, each stream's factors are checked
    against that solution (:mod:`hybrid_vo.fusion.consistency`) and the graph is built again
    with the inflated covariances, ``cfg.consistency_rounds`` times; ``check`` (a dict) then
    receives per stream the factors, how many were inflated and their NEES (mean, median)
    against the fused solution before and after, and under "road_anchor" the pairs whose PnP
    the road anchor rescaled (``cfg.road_anchor_*``, :meth:`StreamFusion.anchor_scale`)."""
    n_pairs = res.done if n_pairs is None else n_pairs
    fusion = StreamFusion(cfg, scales, n_pairs, T0)
    fusion.add_pairs(res, n_pairs)
    rounds = cfg.consistency_rounds if cfg.consistency_window > 0 else 0
    first = None
    inflation: dict = {}
    for _ in range(rounds):
        stats, infl = consistency_check(fusion, fusion.graph.optimize(), cfg)
        first = first or stats
        for key, f in infl.items():
            inflation[key] = inflation.get(key, 1.0) * f
        fusion = StreamFusion(cfg, scales, n_pairs, T0, inflation=inflation)
        fusion.add_pairs(res, n_pairs)
    if check is not None:
        scaled = [v for v in fusion.anchor_scales.values() if v != 1.0]
        if scaled:
            check["road_anchor"] = {"rescaled_pairs": len(scaled), "median_scale": float(np.median(scaled))}
    if check is not None and rounds:
        stats, _ = consistency_check(fusion, fusion.graph.optimize(), cfg)
        for s, st in first.items():
            check[s] = {"factors": st["factors"],
                        **{f"nees_{k}_{when}": d[s][f"nees_{k}"] for k in ("mean", "median")
                           for when, d in (("before", first), ("after", stats))},
                        "inflated": sum(1 for (src, _), f in inflation.items() if src == s and f > 1.0)}
    return fusion.graph, fusion.fallbacks


def consistency_check(fusion: StreamFusion, poses: np.ndarray, cfg) -> tuple[dict, dict]:
    """Each stream's factors in ``fusion`` against the solved ``poses`` (N, 4, 4) ->
    ({source: {"factors", "nees_mean", "nees_median"}}, {(source, i): variance multiplier > 1})."""
    stats, infl = {}, {}
    for s in dict.fromkeys(src for src, *_ in fusion.added):
        rows = [a for a in fusion.added if a[0] == s]
        i = np.array([a[1] for a in rows])
        j = np.array([a[2] for a in rows])
        v = factor_nees(np.stack([a[3] for a in rows]), np.stack([a[4] for a in rows]), relative_of(poses, i, j))
        f = windowed_inflation(v, cfg.consistency_window, cfg.consistency_gate)
        stats[s] = {"factors": len(rows), "nees_mean": float(np.mean(v)), "nees_median": float(np.median(v))}
        infl.update({(s, int(a)): float(x) for a, x in zip(i, f) if x > 1.0})
    return stats, infl
