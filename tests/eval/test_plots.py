"""PNG plots: trajectories (bird's-eye) and errors vs length/speed."""
from __future__ import annotations

import numpy as np

from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
from hybrid_vo.eval.plots import plot_errors_vs_length_speed, plot_trajectories
from hybrid_vo.geometry.se3 import make_pose, rot_y


def loop(n=1500, step=0.5):
    return np.stack([make_pose(rot_y(2 * np.pi * k / n), [60 * np.sin(2 * np.pi * k / n), 0, 60 * np.cos(2 * np.pi * k / n)])
                     for k in range(n)])


def _colour_share(png, rgb, tol=0.06):
    """Share of the image's pixels within tol (per channel, 0-1) of the colour rgb."""
    import matplotlib.colors as mcolors
    import matplotlib.image as mimage

    img = mimage.imread(str(png))[..., :3]
    return float(np.mean(np.all(np.abs(img - np.asarray(mcolors.to_rgb(rgb))) < tol, axis=-1)))


def test_trajectory_plot_draws_each_method_in_its_colour(tmp_path):
    """The PNG holds each trajectory's line colour (tab:blue, tab:red) and the ground truth's
    black, and a method drawn where it differs moves its pixels (not just a blank canvas)."""
    gt = loop(300)
    a = gt.copy()
    a[:, :3, 3] *= 1.05
    b = gt.copy()
    b[:, :3, 3] *= 0.9
    p = plot_trajectories({"a": a, "b": b}, gt, tmp_path / "t.png")
    for c in ("tab:blue", "tab:red"):
        assert _colour_share(p, c) > 0.002, c
    assert _colour_share(p, "black", tol=0.1) > 0.002
    assert _colour_share(p, "tab:green") < 1e-4           # no third method drawn
    only_a = plot_trajectories({"a": a}, gt, tmp_path / "a.png")
    assert _colour_share(only_a, "tab:red") < 1e-4 < _colour_share(only_a, "tab:blue")


def test_error_plot_draws_bins(tmp_path):
    """Errors vs length/speed: the method's colour appears in all four panels' data."""
    import matplotlib.image as mimage

    gt = loop()
    a = gt.copy()
    a[:, :3, 3] *= 1.05
    q = plot_errors_vs_length_speed({"a": kitti_odometry_errors(gt, a)}, tmp_path / "err.png")
    img = mimage.imread(str(q))
    h, w = img.shape[:2]
    quads = [(slice(0, h // 2), slice(0, w // 2)), (slice(0, h // 2), slice(w // 2, w)),
             (slice(h // 2, h), slice(0, w // 2)), (slice(h // 2, h), slice(w // 2, w))]
    import matplotlib.colors as mcolors
    blue = np.asarray(mcolors.to_rgb("tab:blue"))
    for qs in quads:
        assert np.mean(np.all(np.abs(img[qs][..., :3] - blue) < 0.06, axis=-1)) > 2e-4
    # a result without segments draws no data: no blue at all
    e = plot_errors_vs_length_speed({"a": kitti_odometry_errors(gt[:50], a[:50])}, tmp_path / "e0.png")
    assert _colour_share(e, "tab:blue") < 1e-5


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
