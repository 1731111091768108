"""KITTI raw reader: date-folder calibration, drive folders, timestamps, stereo, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from kitti_layout import RAW_DATE as DATE
from kitti_layout import make_kitti_raw as write_raw
from hybrid_vo.datasets.kitti_raw import KittiRaw, parse_timestamps
from hybrid_vo.errors import InputError


def test_tiny_drive(tmp_path):
    date = write_raw(tmp_path)
    s = KittiRaw(date, 7, camera=0, size=(32, 16))
    assert s.source == "kitti_raw" and s.name == f"{DATE}_drive_0007_sync" and len(s) == 6
    assert s.poses is None and s.image(0).shape == (16, 32, 3)
    np.testing.assert_allclose(s.times, 0.1 * np.arange(6), atol=1e-6)
    assert s.stereo.baseline == pytest.approx(27 / 50) and s.right_image(2).shape == (16, 32, 3)
    assert s.intrinsics.fx == pytest.approx(25.0)
    assert list(KittiRaw(date, f"{DATE}_drive_0007_sync", frames=(2, 5)).frame_ids) == [2, 3, 4]
    # velodyne x forward -> camera z: a point 10 m ahead lands on the principal point
    vd = date / f"{DATE}_drive_0007_sync" / "velodyne_points" / "data"
    vd.mkdir(parents=True)
    np.array([[10, 0, 0, 1]], np.float32).tofile(vd / f"{0:010d}.bin")
    dep = KittiRaw(date, 7, size=None).depth(0)
    assert dep[16, 32] == pytest.approx(10.0) and (dep > 0).sum() == 1


def test_bad_raw_inputs(tmp_path):
    date = write_raw(tmp_path)
    with pytest.raises(InputError, match="unknown drive"):
        KittiRaw(date, 8)
    ts = date / f"{DATE}_drive_0007_sync" / "image_00" / "timestamps.txt"
    good = ts.read_text()
    ts.write_text(good.replace("13:02:25.2", "13:02:xx.2"))
    with pytest.raises(InputError, match="line 3: expected 'YYYY-MM-DD"):
        KittiRaw(date, 7)
    ts.write_text("".join(good.splitlines(keepends=True)[:3]))
    with pytest.raises(InputError, match="3 timestamps but frame 5"):
        KittiRaw(date, 7)
    ts.write_text(good)
    cal = date / "calib_cam_to_cam.txt"
    cal.write_text(cal.read_text().replace("S_rect_00: 64 32", "S_rect_00: 1242 375"))
    with pytest.raises(InputError, match="S_rect_00 says 1242x375"):
        KittiRaw(date, 7)
    cal.write_text("P_rect_00: 1 2 3\n")
    with pytest.raises(InputError, match="P_rect_00 needs 12 numbers"):
        KittiRaw(date, 7)


def test_timestamps_parse_nanoseconds(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("2011-09-26 13:02:25.967790592\n2011-09-26 13:02:26.070920448\n")
    t = parse_timestamps(p)
    assert t[1] - t[0] == pytest.approx(0.103129856, abs=1e-6)


def test_real_drive(kitti_raw_root):
    s = KittiRaw(kitti_raw_root / DATE, 1, camera=0, size=(320, 96))
    assert len(s) == 108 and s.full_size == (1242, 375) and s.image(0).shape == (96, 320, 3)
    assert s.stereo.right_camera == 1 and s.stereo.baseline == pytest.approx(0.537, abs=0.005)
    dt = np.diff(s.times)
    assert np.all(dt > 0.09) and np.all(dt < 0.12)  # 10 Hz
    assert s.calib.Tr is not None and s.depth(0) is None  # no scans in this copy
