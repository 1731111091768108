"""Map accuracy and completeness against reference surface samples (pure maths).

accuracy: distances from each map point to the nearest reference point (how wrong the map is);
completeness: distances from each reference point to the nearest map point (how much of the
true surface the map covers). Shares within a threshold are precision and recall of the
surface, and their harmonic mean the F-score (Knapitsch et al. 2017, Tanks and Temples).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class MapQuality:
    """Distances in metres, shares in [0, 1]."""

    n_map: int
    n_ref: int
    threshold: float
    accuracy_median: float      # median map -> reference distance
    accuracy_share: float       # share of map points within threshold of the reference (precision)
    completeness_median: float  # median reference -> map distance
    completeness_share: float   # share of reference points within threshold of the map (recall)
    f_score: float

    def as_dict(self) -> dict:
        return asdict(self)


def nearest_distances(query: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(N,) distance from each query point (N, 3) to its nearest point of ``ref`` (M, 3);
    inf when ref is empty."""
    from scipy.spatial import cKDTree

    query = np.asarray(query, float).reshape(-1, 3)
    if len(ref) == 0:
        return np.full(len(query), np.inf)
    if len(query) == 0:
        return np.zeros(0)
    d, _ = cKDTree(np.asarray(ref, float).reshape(-1, 3)).query(query, k=1)
    return d


def map_quality(map_points: np.ndarray, ref_points: np.ndarray, threshold: float = 0.2,
                completeness_ref: np.ndarray | None = None, ref_tree=None) -> MapQuality:
    """Accuracy of ``map_points`` (N, 3) against ``ref_points`` (M, 3) (the true surface) and
    completeness against ``completeness_ref`` (default: the same points; e.g. only the part of
    the surface the cameras saw). ``ref_tree``: a prebuilt scipy cKDTree of ref_points."""
    from scipy.spatial import cKDTree

    map_points = np.asarray(map_points, float).reshape(-1, 3)
    if ref_tree is not None and len(map_points):
        d_acc = ref_tree.query(map_points, k=1)[0]
    else:
        d_acc = nearest_distances(map_points, ref_points)
    comp_ref = ref_points if completeness_ref is None else completeness_ref
    if len(map_points):
        d_comp = cKDTree(map_points).query(np.asarray(comp_ref, float).reshape(-1, 3), k=1)[0]
    else:
        d_comp = np.full(len(comp_ref), np.inf)
    prec = float(np.mean(d_acc <= threshold)) if len(d_acc) else 0.0
    rec = float(np.mean(d_comp <= threshold)) if len(d_comp) else 0.0
    f = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
    return MapQuality(len(d_acc), len(d_comp), float(threshold),
                      float(np.median(d_acc)) if len(d_acc) else float("inf"), prec,
                      float(np.median(d_comp)) if len(d_comp) else float("inf"), rec, float(f))
