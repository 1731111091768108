import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.flow import (DISFlow, compose_flows, forward_backward_mask, make_flow_estimator,
                                     warp_backward)
from hybrid_vo.frontend.stereo import sgbm_depth
from hybrid_vo.geometry.camera import Intrinsics


def _texture(h=96, w=320, seed=0):
    import cv2

    rng = np.random.default_rng(seed)
    noise = rng.random((h // 4, w // 4)).astype(np.float32)
    img = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    img = (255 * (img - img.min()) / (img.max() - img.min())).astype(np.uint8)
    return np.repeat(img[..., None], 3, axis=2)


def _shift(img, dx, dy):
    import cv2

    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def test_dis_recovers_translation():
    img1 = _texture()
    img2 = _shift(img1, 3.0, -1.5)  # content moves by (+3, -1.5)
    flow = make_flow_estimator("dis")(img1, img2)
    assert flow.shape == (96, 320, 2) and flow.dtype == np.float32
    inner = flow[16:-16, 16:-16]
    assert abs(np.median(inner[..., 0]) - 3.0) < 0.2
    assert abs(np.median(inner[..., 1]) + 1.5) < 0.2


def test_dis_accepts_grey_and_rejects_size_mismatch():
    img1 = _texture()
    est = DISFlow("ultrafast")
    flow = est(img1[..., 0], _shift(img1, 1, 0)[..., 0])
    assert flow.shape == (96, 320, 2)
    with pytest.raises(InputError):
        est(img1, img1[:50])
    with pytest.raises(InputError):
        make_flow_estimator("nope")


def test_forward_backward_mask_consistent_and_inconsistent():
    h, w = 40, 60
    fw = np.zeros((h, w, 2), np.float32)
    fw[..., 0] = 2.0
    bw = -fw.copy()
    m = forward_backward_mask(fw, bw, thresh=0.5)
    assert m[:, : w - 3].all()          # consistent and inside
    assert not m[:, w - 1].any()         # lands outside the image
    bw_bad = bw.copy()
    bw_bad[10:20, 10:20] = 3.0           # inconsistent region (in img2 coordinates)
    m2 = forward_backward_mask(fw, bw_bad, thresh=0.5)
    assert not m2[12:18, 8:17].any()
    assert m2[30:, :40].all()


def test_forward_backward_on_real_pair_shape():
    img1 = _texture(seed=2)
    img2 = _shift(img1, -2.0, 0.5)
    fw, bw, mask = DISFlow().forward_backward(img1, img2)
    assert mask.dtype == bool and mask.mean() > 0.8
    sampled, inside = warp_backward(img2.astype(np.float32), fw)
    err = np.abs(sampled - img1.astype(np.float32))[mask].mean()
    assert err < 6.0


def test_composed_flow_follows_the_point_through_the_middle_frame():
    h, w = 40, 60
    u = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))[0]
    f01 = np.zeros((h, w, 2), np.float32)
    f01[..., 0] = 2.0                           # every point 2 px right
    f12 = np.zeros((h, w, 2), np.float32)
    f12[..., 0] = 0.1 * u                       # then 0.1 x its column in frame 1
    f12[..., 1] = 1.0
    f02 = compose_flows(f01, f12)
    inner = f02[:, : w - 3]
    np.testing.assert_allclose(inner[..., 0], (2.0 + 0.1 * (u + 2.0))[:, : w - 3], atol=1e-4)
    np.testing.assert_allclose(inner[..., 1], 1.0, atol=1e-5)
    assert np.isnan(f02[:, w - 2:]).all()      # their target leaves frame 1: unknown


def test_sgbm_depth_recovers_plane():
    w, h = 320, 96
    intr = Intrinsics(185.0, 185.0, 160.0, 48.0, w, h)
    left = _texture(h, w, seed=3)
    disp = 8.0
    right = _shift(left, -disp, 0.0)   # right image content is shifted left by the disparity
    depth = sgbm_depth(left, right, intr, baseline=0.54)
    expected = 185.0 * 0.54 / disp
    valid = depth[10:-10, 80:-10]
    valid = valid[valid > 0]
    assert valid.size > 0.5 * (h - 20) * (w - 90)
    assert abs(np.median(valid) - expected) / expected < 0.05
    with pytest.raises(InputError):
        sgbm_depth(left, right, intr, baseline=-1)
    with pytest.raises(InputError):
        sgbm_depth(left, right, intr.scaled(160, 48), baseline=0.5)
