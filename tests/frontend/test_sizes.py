"""The front end at every working size up to KITTI's full 1241x376 (issue 13 item 5).

Full size used to crash in cv2.remap (a 1 x N point map with N > SHRT_MAX in
geometry.correspondences); these tests run the full-size path on real frames and check the
dense sampling and the learned depth against direct computations.
"""
import numpy as np
import pytest

from hybrid_vo.frontend.flow import forward_backward_mask, warp_backward

FULL = (1241, 376)


def test_warp_backward_full_size_matches_direct():
    # full-image maps (H x W) are within remap's limits; guard that it stays so
    import cv2

    rng = np.random.default_rng(0)
    W, H = FULL
    field = cv2.resize(rng.uniform(-5, 5, (H // 8, W // 8, 2)).astype(np.float32), (W, H))
    flow = cv2.resize(rng.uniform(-20, 20, (H // 16, W // 16, 2)).astype(np.float32), (W, H))
    sampled, inside = warp_backward(field, flow)
    assert sampled.shape == (H, W, 2) and inside.shape == (H, W)
    vv, uu = np.mgrid[0:H, 0:W]
    x = np.clip(uu + flow[..., 0].astype(np.float64), 0, W - 1)
    y = np.clip(vv + flow[..., 1].astype(np.float64), 0, H - 1)
    x0, y0 = np.minimum(np.floor(x).astype(int), W - 2), np.minimum(np.floor(y).astype(int), H - 2)
    ax, ay = (x - x0)[..., None], (y - y0)[..., None]
    f = field.astype(np.float64)
    direct = ((1 - ax) * (1 - ay) * f[y0, x0] + ax * (1 - ay) * f[y0, x0 + 1]
              + (1 - ax) * ay * f[y0 + 1, x0] + ax * ay * f[y0 + 1, x0 + 1])
    # the field's slope is < 1.25 per px (10 over 8 px) along each axis: rounding the
    # coordinates to 1/32 px (cv2.remap, two channels) moves a sample by < 2 * 1.25 / 64
    np.testing.assert_allclose(sampled[inside], direct[inside], atol=0.04)
    assert forward_backward_mask(flow, -flow).shape == (H, W)


@pytest.fixture(scope="module")
def clip01(kitti_root):
    from hybrid_vo.datasets.kitti import KittiOdometry

    if not (kitti_root / "sequences" / "01" / "image_0").is_dir():
        pytest.skip("KITTI 01 grey images not found")
    return {size: KittiOdometry(kitti_root, "01", camera=0, frames=(10, 12), size=size)
            for size in ((320, 96), (640, 192), None)}


@pytest.fixture(scope="module")
def depth_pred():
    from hybrid_vo.errors import InputError
    from hybrid_vo.frontend.depth import load_depth_predictor

    try:
        return load_depth_predictor()
    except InputError as exc:
        pytest.skip(f"shipped depth weights not available: {exc}")


def test_learned_depth_is_the_same_metric_depth_at_every_working_size(clip01, depth_pred):
    # the network always runs at its 320x96 training size (it reads depth from apparent size:
    # run at 640x192 it scores AbsRel 1.54 on KITTI 00 against 0.44, docs/sizes.md), so a
    # larger working size must give the 320x96 answer, upsampled, in metres
    import cv2

    ref = clip01[(320, 96)]
    d_ref = depth_pred.predict(ref.image(0), ref.intrinsics)
    for size in ((640, 192), None):
        s = clip01[size]
        d = depth_pred.predict(s.image(0), s.intrinsics)
        assert d.shape == (s.intrinsics.height, s.intrinsics.width) and np.isfinite(d).all()
        back = cv2.resize(d, (320, 96), interpolation=cv2.INTER_AREA)
        rel = np.abs(back / d_ref - 1)
        assert np.median(rel) < 0.02, (size, float(np.median(rel)))


def test_pnp_runs_at_full_size_on_a_real_pair(clip01, depth_pred):
    # the crash of issue 13 item 5: the forward-backward check in select_correspondences
    from hybrid_vo.frontend.flow import DISFlow, to_grey
    from hybrid_vo.geometry.correspondences import select_correspondences
    from hybrid_vo.geometry.pnp import estimate_relative_pose
    from hybrid_vo.geometry.se3 import invert

    s = clip01[None]
    assert s.intrinsics.size == FULL
    a, b = s.image(0), s.image(1)
    dis = DISFlow()
    fw, bw = dis(a, b), dis(b, a)
    d = depth_pred.predict(a, s.intrinsics)
    d[~(d < 50)] = 0
    corr = select_correspondences(fw, d, flow_bw=bw, stride=2)
    assert len(corr) > 100 and corr.cells > 40
    r = estimate_relative_pose(fw, d, s.intrinsics, flow_bw=bw, grey_k=to_grey(a), grey_k1=to_grey(b))
    assert r.ok, r.status
    gt = invert(s.poses[0]) @ s.poses[1]
    ratio = np.linalg.norm(r.T_rel[:3, 3]) / np.linalg.norm(gt[:3, 3])
    assert 0.7 < ratio < 1.4, ratio      # learned depth: ~10 % scale error per pair on 01
    cos = r.T_rel[:3, 3] @ gt[:3, 3] / (np.linalg.norm(r.T_rel[:3, 3]) * np.linalg.norm(gt[:3, 3]))
    assert cos > 0.99
