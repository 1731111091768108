"""KITTI odometry reader: clips, cameras, stereo, resizing, pose offsets, extras, bad input."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from kitti_layout import BASELINE, FX, T2X, gt_poses, make_kitti
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.io.poses import write_kitti_poses
from hybrid_vo.errors import InputError


@pytest.fixture()
def root(tmp_path):
    return make_kitti(tmp_path / "kitti")


def test_clip_lists_frames_present(root):
    s = KittiOdometry(root, "04", camera=2, size=(40, 24))
    assert list(s.frame_ids) == list(range(2, 10)) and len(s) == 8
    assert s.source == "kitti" and s.name == "04"
    img = s.image(0)
    assert img.shape == (24, 40, 3) and img.dtype == np.uint8
    np.testing.assert_allclose(s.times, 0.1 * np.arange(2, 10), atol=1e-9)


def test_frames_range_and_missing_frame(root):
    s = KittiOdometry(root, 4, camera=2, frames=(3, 6), size=None)
    assert list(s.frame_ids) == [3, 4, 5] and s.size == (80, 48)
    assert list(s.frames_present) == list(range(2, 10))
    s = KittiOdometry(root, "04", camera=2, frames=(None, 5), size=None)
    assert list(s.frame_ids) == [2, 3, 4]
    with pytest.raises(InputError, match=r"frame 0 requested .*frames present: 2-9"):
        KittiOdometry(root, "04", camera=2, frames=(0, 5))


def test_intrinsics_scaled_with_the_image(root):
    s = KittiOdometry(root, "04", camera=2, size=(40, 24))
    assert s.intrinsics.size == (40, 24)
    assert s.intrinsics.fx == pytest.approx(FX / 2) and s.intrinsics.cx == pytest.approx((39.5 + 0.5) / 2 - 0.5)
    full = KittiOdometry(root, "04", camera=2, size=None)
    # area averaging: the working image is the 2x2 block mean of the full one
    big = full.image(0).astype(float)
    small = s.image(0).astype(float)
    np.testing.assert_allclose(small, big.reshape(24, 2, 40, 2, 3).mean(axis=(1, 3)), atol=0.51)


def test_grey_camera_is_replicated_and_stereo(root):
    s = KittiOdometry(root, "04", camera=0, size=None)
    img = s.image(3)
    assert img.shape == (48, 80, 3)
    assert np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 0], img[..., 2])
    grey = cv2.imread(str(root / "sequences/04/image_0/000003.png"), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(img[..., 0], grey)
    assert s.stereo.right_camera == 1 and s.stereo.baseline == pytest.approx(BASELINE)
    assert s.right_image(0).shape == (48, 80, 3)
    c2 = KittiOdometry(root, "04", camera=2)
    assert c2.stereo.right_camera == 3 and c2.stereo.baseline == pytest.approx(BASELINE)
    rgb = cv2.cvtColor(cv2.imread(str(root / "sequences/04/image_2/000002.png")), cv2.COLOR_BGR2RGB)
    assert np.array_equal(KittiOdometry(root, "04", camera=2, size=None).image(0), rgb)
    assert KittiOdometry(root, "04", camera=3).stereo is None


def test_camera2_poses_carry_the_offset(root):
    gt = gt_poses(12)
    s = KittiOdometry(root, "04", camera=2, size=None)
    # camera 2's centre is 6 cm left of camera 0; world = camera 2 at source frame 0
    centre0 = np.array([-T2X, 0.0, 0.0, 1.0])
    expect_t = np.stack([(gt[k] @ centre0)[:3] - centre0[:3] for k in s.frame_ids])
    np.testing.assert_allclose(s.poses[:, :3, 3], expect_t, atol=1e-9)
    np.testing.assert_allclose(s.poses[:, :3, :3], gt[s.frame_ids, :3, :3], atol=1e-9)
    c0 = KittiOdometry(root, "04", camera=0, size=None)
    np.testing.assert_allclose(c0.poses, gt, atol=1e-9)


def test_depth_and_flow_extras_resized(root):
    s = KittiOdometry(root, "04", camera=2, size=(40, 24))
    d = s.depth(0)
    assert d.shape == (24, 40)
    np.testing.assert_allclose(d[:, :20], 5.0)
    np.testing.assert_allclose(d[:, 20:], 12.0)  # frame 2: 10 + 2, no blending across the edge
    f = s.flow(0)
    assert f.shape == (24, 40, 2)
    np.testing.assert_allclose(f[..., 0], 2.0)
    np.testing.assert_allclose(f[..., 1], -1.0)
    s0 = KittiOdometry(root, "04", camera=0)
    assert s0.flow(0) is None and s0.depth(0) is None and s0.moving_mask(0) is None
    mask = np.zeros((48, 80), np.uint8)
    mask[10:12, 31:33] = 255  # a 2x2 car in the full image -> one or more working pixels
    (root / "sequences/04/mask_2").mkdir()
    cv2.imwrite(str(root / "sequences/04/mask_2/000002.png"), mask)
    m = s.moving_mask(0)
    assert m.shape == (24, 40) and m.dtype == bool and m[5, 15] and m[5, 16] and m.sum() == 2


def test_velodyne_projection(root):
    d = root / "sequences/04/velodyne"
    d.mkdir()
    # Tr shifts z by -0.3: a point at velodyne (0.5, 0.3, 10.3) is at (0.5, 0.3, 10) in camera 0
    pts = np.array([[0.5, 0.3, 10.3, 1], [1.0, 0.6, 20.3, 1], [0, 0, -5, 1], [100, 0, 1.3, 1]], np.float32)
    for f in range(12):
        pts.tofile(d / f"{f:06d}.bin")
    s = KittiOdometry(root, "04", camera=0, size=None)
    dep = s.velodyne_depth(0)
    u, v = 39.5 + FX * 0.05, 23.5 + FX * 0.03  # the nearer of the two points on this pixel wins
    assert dep[int(round(v)), int(round(u))] == pytest.approx(10.0)
    assert (dep > 0).sum() == 1
    # camera 2 sees the same point T2X further right: u2 = cx + fx (x + T2X) / z
    dep2 = s.velodyne_depth(0, camera=2)
    assert dep2[int(round(v)), int(round(39.5 + FX * (0.5 + T2X) / 10))] == pytest.approx(10.0)
    small = s.velodyne_depth(0, camera=0, full_resolution=False)
    assert small.shape == (48, 80)
    assert KittiOdometry(root, "04", camera=0, size=(40, 24)).velodyne_depth(0).shape == (24, 40)


def test_bad_inputs(tmp_path):
    root = make_kitti(tmp_path / "k", extras=False)
    seq = root / "sequences/04"
    with pytest.raises(InputError, match="unknown sequence '07'"):
        KittiOdometry(root, "07")
    with pytest.raises(InputError, match="size must be"):
        KittiOdometry(root, "04", size=(0, 96))
    # mixed image sizes
    cv2.imwrite(str(seq / "image_2/000005.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="mixed image sizes") as ei:
        KittiOdometry(root, "04", camera=2)
    assert "000005.png" in str(ei.value)
    # unreadable image
    (seq / "image_2/000005.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="not a PNG") as ei:
        KittiOdometry(root, "04", camera=2)
    assert "000005.png" in str(ei.value)
    # empty clip
    for p in (seq / "image_3").iterdir():
        p.unlink()
    with pytest.raises(InputError, match="empty clip"):
        KittiOdometry(root, "04", camera=3)
    # image deleted after opening
    s = KittiOdometry(root, "04", camera=0)
    (seq / "image_0/000001.png").unlink()
    with pytest.raises(InputError, match="image not found"):
        s.image(1)


def test_pose_count_mismatch_and_bad_calib(tmp_path):
    root = make_kitti(tmp_path / "k", extras=False)
    write_kitti_poses(root / "poses/04.txt", gt_poses(11))
    with pytest.raises(InputError, match="11 poses but .* 12 times"):
        KittiOdometry(root, "04", camera=2)
    write_kitti_poses(root / "poses/04.txt", gt_poses(5))
    with pytest.raises(InputError, match="frame 9 is used"):
        KittiOdometry(root, "04", camera=2)
    write_kitti_poses(root / "poses/04.txt", gt_poses(12))
    calib = root / "sequences/04/calib.txt"
    text = calib.read_text()
    calib.write_text(text.replace("P2:", "P2_broken:"))
    with pytest.raises(InputError, match="P2 is missing") as ei:
        KittiOdometry(root, "04")
    assert "calib.txt" in str(ei.value)
    calib.write_text(text.replace("P3: ", "P3: 1 2 "))
    with pytest.raises(InputError, match="P3 needs 12 numbers"):
        KittiOdometry(root, "04")
    calib.write_text(text.replace("Tr:", "Tr_velo_to_cam:"))
    assert KittiOdometry(root, "04").calib.Tr is not None
    calib.write_text("garbage\n")
    with pytest.raises(InputError, match="expected 'KEY: values'"):
        KittiOdometry(root, "04")


def test_non_consecutive_frames(tmp_path):
    root = make_kitti(tmp_path / "k", present=[0, 1, 2, 5, 6], extras=False)
    with pytest.raises(InputError, match=r"not consecutive \(0-2, 5-6\)"):
        KittiOdometry(root, "04", camera=2)
    assert len(KittiOdometry(root, "04", camera=2, frames=(5, None))) == 2


# --- the real clips in ../shared/data ----------------------------------------------------

def test_real_sequence_00(kitti_root):
    s = KittiOdometry(kitti_root, "00", camera=2, size=(320, 96))
    assert len(s) == 10 and s.size == (320, 96) and s.image(0).shape == (96, 320, 3)
    assert s.stereo.right_camera == 3 and 0.5 < s.stereo.baseline < 0.56
    assert s.poses.shape == (10, 4, 4)
    np.testing.assert_allclose(s.poses[0], np.eye(4), atol=1e-6)
    # the car drives forward along z about 0.8 m per frame at the start of 00
    step = np.linalg.norm(s.poses[9, :3, 3] - s.poses[0, :3, 3]) / 9
    assert 0.5 < step < 1.5 and s.poses[9, 2, 3] > 5
    d = s.depth(0)  # velodyne projection: the scans of 00 are present
    assert d.shape == (96, 320) and (d > 0).sum() > 5000
    assert 1.0 < d[d > 0].min() and d.max() < 120
    full = s.velodyne_depth(0, full_resolution=True)
    assert full.shape == (376, 1241) and (full > 0).sum() > 15000
    # the velodyne sees at most ~2 deg above the horizon: no returns in the top rows
    rows = np.nonzero((full > 0).any(axis=1))[0]
    assert rows.min() > 50


def test_real_grey_clip_01(kitti_root):
    s = KittiOdometry(kitti_root, "01", camera=0, frames=(10, 51), size=None)
    assert len(s) == 41 and s.size == (1241, 376) and s.poses.shape == (41, 4, 4)
    img = s.image(0)
    assert np.array_equal(img[..., 0], img[..., 2])
    with pytest.raises(InputError, match="frame 10 requested"):
        KittiOdometry(kitti_root, "01", camera=2, frames=(0, 20))
