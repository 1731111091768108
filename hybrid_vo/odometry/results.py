"""What the odometry produces over a run: per-pair stream results (resumable on disk), the
stage timings, and the run's result.

Every stream stores, per frame pair k (frames k, k+1), a
:class:`~hybrid_vo.streams.PairMeasurement`: T_rel (camera k+1 in camera k), a 6x6
covariance in the frame of camera k (rotation first, docs/conventions.md), an ok flag and a
status string. A stride-s PnP stream (:func:`~hybrid_vo.streams.skip_stream`) holds
frames i -> i + s at entry i.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.streams import ALWAYS_STORED, skip_stride

# Named stages timed per pair (seconds). skip: the stride-s PnP factors (their flow + PnP).
STAGES = ("read", "flow", "depth", "pnp", "skip", "lvo", "road", "fusion")
# the stages each stream needs (frames/s of a method run alone)
STREAM_STAGES = {"pnp": ("pnp",), "lvo": ("lvo",), "road": ("pnp", "road")}
# per-pair figures (StreamResults.aux) and the value of a pair that has none
AUX_FILL = {"depth_factor": 1.0, "road_depth_factor": 1.0, "road_rig_normal": 0.0, "road_length": float("nan")}


class Stopwatch:
    """Seconds per named stage (STAGES) of one pair: :meth:`lap` books the time since the last
    mark to a stage, :meth:`pause` moves the mark without booking (waits), :meth:`add` books
    time measured elsewhere (another thread); :meth:`elapsed` is the wall time since start."""

    def __init__(self):
        self.start = self.mark = time.perf_counter()
        self.seconds = dict.fromkeys(STAGES, 0.0)

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.seconds[stage] += now - self.mark
        self.mark = now

    def pause(self) -> None:
        self.mark = time.perf_counter()

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] += seconds

    def row(self) -> list[float]:
        return [self.seconds[s] for s in STAGES]

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


@dataclass
class PairOutput:
    """Everything one step measured for pair k.

    measurements: {stream name: PairMeasurement}, the skip factors' under their
    :func:`~hybrid_vo.streams.skip_stream` names (entry k + 1 - stride); aux: {name: float} per-pair figures (the
    road's depth factors, whether the rig's normal carried the homography, the road's length);
    seconds: {stage: seconds} of the stages the step ran (STAGES)."""

    measurements: dict = field(default_factory=dict)
    aux: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)


@dataclass
class StreamResults:
    """Per-pair results of every stream for pairs 0..n_pairs-1 (pair k = frames k, k+1).

    T: {stream: (M, 4, 4)}, cov: {stream: (M, 6, 6)} (frame of camera k), ok: {stream: (M,)
    bool}, status: {stream: (M,) str}; times: (M, len(STAGES)) seconds per stage; wall: (M,)
    seconds per pair end to end (less than the stages' sum where they ran in parallel, plus
    batch fusion's share; the checkpoint writes every ``run.checkpoint_every`` pairs are not
    in it); done: pairs filled.
    """

    n_pairs: int
    T: dict = field(default_factory=dict)
    cov: dict = field(default_factory=dict)
    ok: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    times: np.ndarray | None = None
    wall: np.ndarray | None = None
    done: int = 0
    state: dict = field(default_factory=dict)  # JSON-able estimator state as of ``done`` (the road trackers)
    aux: dict = field(default_factory=dict)    # {name: (M,) float} per-pair figures (the road's depth factor)

    @classmethod
    def empty(cls, n_pairs: int, names=ALWAYS_STORED) -> "StreamResults":
        r = cls(n_pairs)
        for s in names:
            r.T[s] = np.tile(np.eye(4), (n_pairs, 1, 1))
            r.cov[s] = np.tile(np.eye(6), (n_pairs, 1, 1))
            r.ok[s] = np.zeros(n_pairs, bool)
            r.status[s] = np.array(["not_run"] * n_pairs, dtype=object)
        r.times = np.full((n_pairs, len(STAGES)), np.nan)
        r.wall = np.full(n_pairs, np.nan)
        return r

    def set(self, stream: str, k: int, T: np.ndarray, cov: np.ndarray, ok: bool, status: str) -> None:
        """Store one measurement of ``stream`` at entry ``k``."""
        self.T[stream][k], self.cov[stream][k] = T, cov
        self.ok[stream][k], self.status[stream][k] = ok, status

    def store(self, k: int, out: PairOutput) -> None:
        """Store what the step measured for pair k: each measurement at its entry (a skip
        factor's at k + 1 - stride) and the per-pair figures (their arrays made on first use)."""
        for name, m in out.measurements.items():
            stride = skip_stride(name)
            self.set(name, k if stride is None else k + 1 - stride, m.T_rel, m.cov, m.ok, m.status)
        for name, v in out.aux.items():
            if name not in self.aux:
                self.aux[name] = np.full(self.n_pairs + 1, AUX_FILL.get(name, np.nan))
            self.aux[name][k] = v

    def save(self, path: Path, meta: dict) -> None:
        """Atomic write (temporary file + rename)."""
        arrays = {"done": np.array(self.done), "times": self.times, "wall": self.wall,
                  "meta": np.array(json.dumps(meta)), "names": np.array(list(self.T)),
                  "state": np.array(json.dumps(self.state)), "aux_names": np.array(list(self.aux), dtype=str)}
        for a in self.aux:
            arrays[f"aux_{a}"] = self.aux[a]
        for s in self.T:
            arrays[f"{s}_T"] = self.T[s]
            arrays[f"{s}_cov"] = self.cov[s]
            arrays[f"{s}_ok"] = self.ok[s]
            arrays[f"{s}_status"] = np.array([str(x) for x in self.status[s]])
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path, meta: dict) -> "StreamResults":
        """The checkpoint at ``path``; InputError when it is unreadable or of another run
        (``meta`` differs: the keys that differ are named)."""
        try:
            z = np.load(path, allow_pickle=False)
            old = json.loads(str(z["meta"]))
        except Exception as exc:  # noqa: BLE001 - a broken checkpoint is bad input
            raise InputError(f"unreadable checkpoint ({type(exc).__name__}); delete it to start over",
                             path) from None
        if old != meta:
            diff = sorted(k for k in set(old) | set(meta) if old.get(k) != meta.get(k))
            raise InputError(f"checkpoint is of another run (differs in {', '.join(diff)}); "
                             "delete it or choose another --out", path)
        r = cls(int(meta["n_pairs"]))
        for s in [str(x) for x in z["names"]]:
            r.T[s] = z[f"{s}_T"]
            r.cov[s] = z[f"{s}_cov"]
            r.ok[s] = z[f"{s}_ok"]
            r.status[s] = z[f"{s}_status"].astype(object)
        r.times = z["times"]
        r.wall = z["wall"] if "wall" in z.files else np.full(r.n_pairs, np.nan)  # older checkpoints
        r.done = int(z["done"])
        r.state = json.loads(str(z["state"])) if "state" in z.files else {}
        if "aux_names" in z.files:
            r.aux = {str(a): z[f"aux_{a}"] for a in z["aux_names"]}
        return r


@dataclass
class PipelineResult:
    """Outputs of :func:`hybrid_vo.pipeline.run_pipeline`.

    trajectories: {"pnp", "lvo", "fused": (N, 4, 4)} T_world_cam (streams that ran);
    streams: per-pair :class:`StreamResults`; stage_ms: {stage: median ms per pair};
    fps: {method: frames/s}, a single stream's from the stages it needs, the fused one's from
    the measured wall time per pair (:func:`method_fps`); marginals: (N, 6, 6) of the
    fused poses (GTSAM local tangent) or None; notes: what fell back and why.
    """

    trajectories: dict
    streams: StreamResults
    stage_ms: dict
    fps: dict
    marginals: np.ndarray | None
    notes: list
    depth_source: str
    fused_fallbacks: int = 0
    cov_scales: dict = field(default_factory=dict)  # fusion-time multipliers per stream
    # per stream: factors, inflated, NEES mean / median against the fused poses before and
    # after the consistency check (fusion.consistency_*)
    fusion_check: dict = field(default_factory=dict)
    # with depth.adapt: its steps, seconds, scale and road heights (AdaptedDepth.summary)
    depth_adapt: dict | None = None


def stage_medians_ms(times: np.ndarray) -> dict:
    """{stage: median ms per pair} of a (M, len(STAGES)) seconds table (0 where never timed)."""
    return {st: float(np.nanmedian(times[:, i]) * 1e3) if np.any(np.isfinite(times[:, i])) else 0.0
            for i, st in enumerate(STAGES)}


def method_fps(times: np.ndarray, streams: list[str], fused: bool, wall: np.ndarray | None = None) -> dict:
    """Frames per second of each method: a single stream's from the median per-pair time of
    the stages it uses (as if run alone); the fused one's from the median measured wall time
    per pair (``wall``, (M,) s) where it is known, else from the sum of all stages."""
    col = {s: i for i, s in enumerate(STAGES)}

    def fps(stages):
        t = np.nansum(times[:, [col[s] for s in stages]], axis=1)
        t = t[np.isfinite(t) & (t > 0)]
        return float(1.0 / np.median(t)) if t.size else float("nan")

    out = {}
    for s in streams:
        out[s] = fps(["read", "flow", "depth", *STREAM_STAGES.get(s, (s,))])
    if fused:
        w = np.asarray(wall if wall is not None else [], float)
        w = w[np.isfinite(w) & (w > 0)]
        out["fused"] = (float(1.0 / np.median(w)) if w.size
                        else fps(list(STAGES)))
    return out
