"""Metric depth per frame of a sequence, from the configured source: the one policy the
pipeline, ``hybrid-vo map`` and the L-VO data cache share.

Sources: "learned" (the depth network), "sgbm" (stereo, needs a right camera), "gt" (the
dataset's depth: synthetic worlds, projected velodyne) and "auto" (learned, else SGBM, else
ground truth). A learned source whose weights do not load falls back to SGBM when
``fallback="sgbm"`` and the sequence has a right camera (said in the notes), else it is an
InputError naming what is missing.
"""
from __future__ import annotations

import logging

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.stereo import sgbm_depth

log = logging.getLogger(__name__)
SOURCES = ("learned", "sgbm", "gt", "auto")


def drop_unconfident(depth: np.ndarray, confidence: np.ndarray | None, min_confidence: float) -> np.ndarray:
    """``depth`` (H, W) with NaN (no depth) where ``confidence`` (H, W) is below
    ``min_confidence``; ``depth`` itself without a confidence or with ``min_confidence`` <= 0."""
    if confidence is None or min_confidence <= 0:
        return depth
    return np.where(np.asarray(confidence) >= min_confidence, depth, np.float32(np.nan)).astype(np.float32)


class DepthSource:
    """``depth(i, image=None)`` -> (H, W) float32 metric depth of frame i at the working size,
    0 = invalid. ``kind`` says which source runs ("learned", "sgbm" or "gt").

    seq: a :class:`~hybrid_vo.datasets.base.Sequence`; source: one of SOURCES; weights:
    learned depth checkpoint (None or "" = the shipped one); fallback: "sgbm" | "none";
    learned_max_depth: learned depth at or beyond this (m) is set invalid (the network
    saturates near its range end on sky); notes: a list the fallbacks are appended to;
    backend: the network's inference engine ("auto" | "torch" | "onnxruntime").
    """

    def __init__(self, seq, source: str = "learned", weights=None, fallback: str = "sgbm",
                 learned_max_depth: float = float("inf"), notes: list | None = None,
                 predictor=None, backend: str = "auto"):
        if source not in SOURCES:
            raise InputError(f"depth source must be one of {', '.join(SOURCES)}, got {source!r}")
        self.seq = seq
        self.learned_max_depth = float(learned_max_depth)
        self._pred = predictor
        self.kind = source
        if source in ("learned", "auto") and predictor is None:
            try:
                from hybrid_vo.frontend.depth import load_depth_predictor

                self._pred = load_depth_predictor(str(weights) if weights else None, backend=backend)
                self.kind = "learned"
            except (ImportError, InputError, FileNotFoundError) as exc:
                why = f"learned depth model not available ({type(exc).__name__}: {exc})"
                if source == "auto":
                    self.kind = "sgbm" if seq.stereo is not None else "gt"
                    self._fell_back(f"{why}; using {self.kind} depth", notes)
                elif fallback == "sgbm" and seq.stereo is not None:
                    self.kind = "sgbm"
                    self._fell_back(f"{why}; falling back to stereo SGBM depth", notes)
                else:
                    raise InputError(f"{why}, and sequence {seq.name} camera {seq.camera} has no "
                                     "right images for the SGBM fallback (depth source gt works "
                                     "for synthetic worlds)") from None
        elif source == "learned":
            self.kind = "learned"
        if self.kind == "sgbm" and seq.stereo is None:
            raise InputError(f"depth source sgbm: sequence {seq.name} camera {seq.camera} has no "
                             "right images")
        if self.kind == "gt" and seq.depth(0) is None:
            raise InputError(f"depth source gt: sequence {seq.name} ({seq.source}) has no "
                             "ground-truth depth (depth_N/ or velodyne); use sgbm or learned")

    @classmethod
    def from_config(cls, seq, cfg, notes: list | None = None) -> "DepthSource":
        """From a :class:`~hybrid_vo.odometry.config.DepthConfig`."""
        return cls(seq, cfg.source, cfg.weights, cfg.fallback, cfg.learned_max_depth, notes, backend=cfg.backend)

    @staticmethod
    def _fell_back(msg: str, notes: list | None) -> None:
        log.warning(f"hybrid-vo: {msg}")
        if notes is not None:
            notes.append(msg)

    def __call__(self, i: int, image: np.ndarray | None = None) -> np.ndarray:
        """Depth of frame i; ``image`` is frame i's image when the caller has read it."""
        return self.with_confidence(i, image)[0]

    def with_confidence(self, i: int, image: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(depth (H, W) float32 m, confidence (H, W) float32 in [0, 1] or None) of frame i:
        a confidence only where the learned network has a confidence channel
        (:func:`~hybrid_vo.frontend.depth.confidence_from_error`)."""
        seq = self.seq
        if self.kind == "gt":
            d = seq.depth(i)
            if d is None:
                raise InputError(f"sequence {seq.name} frame {int(seq.frame_ids[i])} has no "
                                 "ground-truth depth")
            return np.asarray(d, dtype=np.float32), None
        img = seq.image(i) if image is None else image
        if self.kind == "learned":
            from hybrid_vo.frontend.depth import confidence_from_error

            d, err = self._pred.predict_with_error(img, seq.intrinsics)
            d = np.asarray(d, dtype=np.float32)
            if np.isfinite(self.learned_max_depth):
                d[~(d < self.learned_max_depth)] = 0.0
            return d, (None if err is None else confidence_from_error(err))

        return sgbm_depth(img, seq.right_image(i), seq.intrinsics, seq.stereo.baseline), None


class BlockDepthSource:
    """Depth from a different :class:`DepthSource` per block of frames (online depth
    adaptation): ``blocks`` (first frame index, source) in frame order, the first starting at
    0; frame i's depth comes from the last block that starts at or before i."""

    def __init__(self, blocks):
        blocks = list(blocks)
        if not blocks or blocks[0][0] != 0 or any(a[0] >= b[0] for a, b in zip(blocks, blocks[1:])):
            raise ValueError(f"depth blocks must start at frame 0 and increase, got {[b[0] for b in blocks]}")
        self._starts = np.array([int(b[0]) for b in blocks])
        self._sources = [b[1] for b in blocks]
        self.kind = self._sources[0].kind
        self.seq = self._sources[0].seq

    def source_of(self, i: int) -> DepthSource:
        """The source that serves frame i."""
        return self._sources[int(np.searchsorted(self._starts, i, side="right")) - 1]

    def __call__(self, i: int, image: np.ndarray | None = None) -> np.ndarray:
        return self.source_of(i)(i, image)

    def with_confidence(self, i: int, image: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        return self.source_of(i).with_confidence(i, image)
