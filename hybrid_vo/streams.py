"""The pose streams of a run: their names and what a stream measures of a pair.

Below every package that handles streams (odometry measures them, fusion fuses them, eval scores
them), so each takes the names from here. A stream's estimate of the pair k -> k+1 is a :class:`PairMeasurement`: T_rel (camera k+1 in
camera k), a 6x6 covariance in the frame of camera k (rotation first, docs/conventions.md), an ok
flag and a status. A stride-s PnP factor (:func:`skip_stream`) measures frame i -> i + s and is
stored at entry i.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

import numpy as np


class Stream(str, enum.Enum):
    """The pose streams of a run. A member equals its name ("pnp", ...), the name that configs,
    checkpoints and summaries use."""

    PNP = "pnp"     # PnP/RANSAC on the flow and the learned depth (essential matrix + depth scale)
    LVO = "lvo"     # the L-VO network on the flow and both frames' inverse depth
    ROAD = "road"   # the road homography's metric length on PnP's rotation and direction

    def __str__(self) -> str:
        return self.value


# the stream names as a typed config field takes them (the members' values, listed once above)
StreamName = Literal[tuple(s.value for s in Stream)]  # type: ignore[misc]
ALL_STREAMS = tuple(s.value for s in Stream)
ALWAYS_STORED = (Stream.PNP.value, Stream.LVO.value)   # every run's results hold these (road: when it runs)


def skip_stream(s: int) -> str:
    """Name of the PnP stream over stride ``s`` (entry i holds frames i -> i + s)."""
    return f"pnp_s{int(s)}"


def skip_stride(name: str) -> int | None:
    """The stride of a skip stream's name (:func:`skip_stream`), None for other streams."""
    return int(name[5:]) if name.startswith("pnp_s") else None


@dataclass(frozen=True)
class PairMeasurement:
    """One stream's estimate of a pair: T_rel (4, 4), cov (6, 6) (rotation first, frame of the
    pair's first camera), ok, status ("ok" or why not)."""

    T_rel: np.ndarray
    cov: np.ndarray
    ok: bool
    status: str

    @classmethod
    def failed(cls, status: str) -> "PairMeasurement":
        """A pair the stream could not measure (identity pose, unit covariance, ok False)."""
        return cls(np.eye(4), np.eye(6), False, status)
