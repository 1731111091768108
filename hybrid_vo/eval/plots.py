"""PNG plots of results (matplotlib, Agg backend): bird's-eye trajectories of several methods
against the ground truth, and KITTI errors against path length and speed (the paper's
Fig. 4, the devkit's error plots). Files are written atomically.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hybrid_vo.eval.kitti_metric import KittiErrors
from hybrid_vo.io.atomic import write_figure_atomic

_COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
            "tab:olive", "tab:cyan"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> Path:
    return write_figure_atomic(fig, path, dpi=110, bbox_inches="tight")


def plot_trajectories(trajectories: dict[str, np.ndarray], gt: np.ndarray | None, path: str | os.PathLike,
                      title: str | None = None) -> Path:
    """Bird's-eye view (x right, z forward: the KITTI ground plane) of (N, 4, 4) trajectories
    {method: poses} and the ground truth, with the start marked. Returns the PNG path."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    try:
        if gt is not None:
            g = np.asarray(gt)[:, :3, 3]
            ax.plot(g[:, 0], g[:, 2], color="black", lw=2.0, label="ground truth")
        for k, (name, P) in enumerate(trajectories.items()):
            p = np.asarray(P)[:, :3, 3]
            ax.plot(p[:, 0], p[:, 2], color=_COLOURS[k % len(_COLOURS)], lw=1.3, label=name)
        start = np.asarray(gt if gt is not None else next(iter(trajectories.values())))[0, :3, 3]
        ax.plot(start[0], start[2], "ks", ms=6, label="start")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if title:
            ax.set_title(title)
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_errors_vs_length_speed(errors, path: str | os.PathLike, title: str | None = None) -> Path:
    """Translation (%) and rotation (deg/100 m) errors against segment length (m) and speed
    (km/h) for {method: KittiErrors} (or one KittiErrors), binned as the devkit does.
    Returns the PNG path."""
    if isinstance(errors, KittiErrors):
        errors = {"estimate": errors}
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    try:
        for k, (name, e) in enumerate(errors.items()):
            c = _COLOURS[k % len(_COLOURS)]
            bl, bs = e.by_length(), e.by_speed()
            if bl:
                L = [b[0] for b in bl]
                axes[0, 0].plot(L, [b[1] for b in bl], "o-", color=c, label=name)
                axes[0, 1].plot(L, [b[2] for b in bl], "o-", color=c, label=name)
            if bs:
                v = [3.6 * b[0] for b in bs]
                axes[1, 0].plot(v, [b[1] for b in bs], "s-", color=c, label=name)
                axes[1, 1].plot(v, [b[2] for b in bs], "s-", color=c, label=name)
        labels = [("Path length [m]", "Translation error [%]"), ("Path length [m]", "Rotation error [deg/100 m]"),
                  ("Speed [km/h]", "Translation error [%]"), ("Speed [km/h]", "Rotation error [deg/100 m]")]
        for ax, (xl, yl) in zip(axes.ravel(), labels):
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_ylim(bottom=0)
            ax.grid(True, alpha=0.3)
            if ax.lines:
                ax.legend(fontsize=8)
            else:
                ax.text(0.5, 0.5, "no bin with 3 or more segments", ha="center", va="center",
                        transform=ax.transAxes, color="grey")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        return _save(fig, path)
    finally:
        plt.close(fig)
