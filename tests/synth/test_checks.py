"""camera_clearance: the camera height over a flat road, and less where the ground rises."""
import numpy as np

from hybrid_vo.synth.checks import camera_clearance
from hybrid_vo.synth.rig import kitti_intrinsics


def _road(h):
    intr = kitti_intrinsics((320, 96))
    v = np.arange(96, dtype=np.float64)[:, None] * np.ones((1, 320))
    with np.errstate(divide="ignore"):
        return intr, np.where(v > intr.cy + 1, h * intr.fy / (v - intr.cy), 0.0).astype(np.float32)


def test_clearance_reads_the_camera_height():
    intr, z = _road(1.65)
    assert abs(camera_clearance(z, intr) - 1.65) < 1e-3
    intr, z = _road(0.4)  # the surface rose to 0.4 m under the camera
    assert abs(camera_clearance(z, intr) - 0.4) < 1e-3
    assert np.isnan(camera_clearance(np.zeros((96, 320), np.float32), intr))


def test_clear_pairs_needs_both_frames():
    from hybrid_vo.lvo.train_data import clear_pairs

    ok = clear_pairs(np.array([1.65, 1.6, 1.2, 1.66, 1.7]), 0.15)
    assert ok.tolist() == [True, False, False, True]
