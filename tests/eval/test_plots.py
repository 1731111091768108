"""PNG plots: trajectories (bird's-eye) and errors vs length/speed."""
from __future__ import annotations

import numpy as np

from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
from hybrid_vo.eval.plots import plot_errors_vs_length_speed, plot_trajectories
from hybrid_vo.geometry.se3 import make_pose, rot_y


def loop(n=1500, step=0.5):
    return np.stack([make_pose(rot_y(2 * np.pi * k / n), [60 * np.sin(2 * np.pi * k / n), 0, 60 * np.cos(2 * np.pi * k / n)])
                     for k in range(n)])


def test_plots_write_pngs(tmp_path):
    import cv2

    gt = loop()
    a, b = gt.copy(), gt.copy()
    a[:, :3, 3] *= 1.05
    b[:, :3, 3] *= 0.9
    p = plot_trajectories({"a": a, "b": b}, gt, tmp_path / "t" / "traj.png", title="loop")
    img = cv2.imread(str(p))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 300
    assert not list((tmp_path / "t").glob(".*tmp*"))  # written atomically
    errs = {"a": kitti_odometry_errors(gt, a), "b": kitti_odometry_errors(gt, b)}
    q = plot_errors_vs_length_speed(errs, tmp_path / "err.png")
    img = cv2.imread(str(q))
    assert img is not None and img.shape[1] > 600
    # a single result and one without segments are drawn too
    plot_errors_vs_length_speed(kitti_odometry_errors(gt[:50], gt[:50]), tmp_path / "empty.png")
    assert (tmp_path / "empty.png").stat().st_size > 1000
