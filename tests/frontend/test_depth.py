import numpy as np
import pytest
import torch

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.depth import DepthPredictor, export_depth_weights, load_depth_predictor
from hybrid_vo.frontend.depth_net import DepthNet
from hybrid_vo.frontend.losses import monocular_pose_loss, stereo_losses, supervised_inv_depth_loss
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.training import read_checkpoint, save_checkpoint

TINY = dict(enc=(4, 8, 8, 8, 8), dec=(4, 4, 8, 8, 8))


def _texture(h, w, seed=0):
    import cv2

    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.random((h // 4, w // 4)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    img = (img - img.min()) / (img.max() - img.min())
    return torch.from_numpy(np.repeat(img[None], 3, 0))[None].float()


def test_depthnet_shapes_range_and_arch_roundtrip():
    net = DepthNet(**TINY).eval()
    with torch.no_grad():
        outs = net(torch.rand(2, 3, 64, 128))
    assert [tuple(o.shape) for o in outs] == [(2, 2, 64, 128), (2, 2, 32, 64), (2, 2, 16, 32), (2, 2, 8, 16)]
    for o in outs:
        assert float(o.min()) >= 1 / 100.0 - 1e-6 and float(o.max()) <= 1 / 0.5 + 1e-6
    # starts near 10 m
    assert abs(float(outs[0].median()) - 0.1) < 0.02
    again = DepthNet.from_arch(net.arch())
    assert again.arch() == net.arch()


def test_stereo_loss_prefers_true_disparity():
    h, w = 32, 96
    right = _texture(h, w, 1)
    d_true = 4.0
    # left pixel (u, v) sees right pixel (u - d): left = right shifted right by d
    from hybrid_vo.frontend.losses import shift_horizontal

    left = shift_horizontal(right, torch.full((1, 1, h, w), d_true), -1.0)
    f0b = torch.tensor([100.0])
    def total(d):
        q = torch.full((1, 1, h, w), d / 100.0)
        L = stereo_losses(left, right, q, q, f0b)
        return float(L["appearance"])
    assert total(d_true) < 0.3 * total(1.0)
    assert total(d_true) < 0.3 * total(8.0)


def test_mono_pose_loss_prefers_true_depth():
    h, w, f, Z, tx = 32, 96, 50.0, 5.0, 0.5
    K = torch.tensor([[[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]]])
    src = _texture(h, w, 2)
    shift = f * tx / Z                      # source camera at +tx sees the plane shifted left
    from hybrid_vo.frontend.losses import shift_horizontal

    tgt = shift_horizontal(src, torch.full((1, 1, h, w), shift), -1.0)
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = -tx                        # target point X -> source frame X - tx
    def loss(z):
        return float(monocular_pose_loss(tgt, [src], torch.full((1, 1, h, w), z), K, [T]))
    assert loss(Z) < 0.5 * loss(2 * Z) and loss(Z) < 0.5 * loss(Z / 2)


def test_supervised_loss_zero_at_target_and_masks_invalid():
    q = torch.rand(1, 1, 8, 8) + 0.1
    valid = torch.ones_like(q, dtype=torch.bool)
    assert float(supervised_inv_depth_loss(q, q, valid)) < 1e-6
    wrong = q.clone()
    wrong[..., :4] = 5.0
    valid[..., :4] = False
    assert float(supervised_inv_depth_loss(wrong, q, valid)) < 1e-6
    assert float(supervised_inv_depth_loss(wrong, q, torch.ones_like(valid))) > 0.5


def test_predictor_focal_scaling_and_resizing():
    torch.manual_seed(0)
    net = DepthNet(**TINY)
    pred = DepthPredictor(net, size=(128, 64))
    img = (np.random.default_rng(0).random((64, 128, 3)) * 255).astype(np.uint8)
    intr = Intrinsics(60.0, 60.0, 64.0, 32.0, 128, 64)
    d1 = pred.predict(img, intr)
    d2 = pred.predict(img, Intrinsics(120.0, 120.0, 64.0, 32.0, 128, 64))
    assert d1.shape == (64, 128) and d1.dtype == np.float32
    np.testing.assert_allclose(d2, 2 * d1, rtol=1e-5)
    q = pred.predict_inv_depth_normalised(img)
    np.testing.assert_allclose(d1, (1 / q) * 60.0 / net.f0, rtol=1e-5)
    # a 2x larger image with 2x focal: same focal at the network size -> same depth (resized)
    import cv2

    big = cv2.resize(img, (256, 128), interpolation=cv2.INTER_LINEAR)
    d_big = pred.predict(big, intr.scaled(256, 128))
    assert d_big.shape == (128, 256)
    assert abs(np.median(d_big) / np.median(d1) - 1) < 0.05
    with pytest.raises(InputError):
        pred.predict(img, intr.scaled(64, 32))


def test_load_depth_predictor_errors(tmp_path):
    net = DepthNet(**TINY)
    p = save_checkpoint(tmp_path / "d.pt", net, None, arch=net.arch(), config={"data": {"size": [128, 64]}})
    pred = load_depth_predictor(p)
    assert pred.size == (128, 64)
    shipped = export_depth_weights(p, tmp_path / "ship.pt")
    assert load_depth_predictor(shipped).net.arch() == net.arch()
    # exported as a blend with the checkpoint it was fine-tuned from: halfway between the two
    torch.manual_seed(1)
    other = save_checkpoint(tmp_path / "d0.pt", DepthNet(**TINY), None, arch=net.arch(),
                            config={"data": {"size": [128, 64]}})
    blend = export_depth_weights(p, tmp_path / "blend.pt", start=other, alpha=0.5)
    k = next(iter(net.state_dict()))
    w_end, w_start, w_mid = (load_depth_predictor(f).net.state_dict()[k].float() for f in (p, other, blend))
    assert torch.allclose(w_mid, 0.5 * (w_end + w_start), atol=2e-3)      # float16 shipping
    assert not torch.allclose(w_end, w_start, atol=1e-2)
    assert read_checkpoint(blend)["config"]["export"] == {"start": str(other), "alpha": 0.5}
    with pytest.raises(InputError, match="another architecture"):
        export_depth_weights(p, tmp_path / "x.pt", start=save_checkpoint(
            tmp_path / "o.pt", DepthNet(enc=(8, 8, 8, 8, 8), dec=(4, 4, 8, 8, 8)), None,
            arch=DepthNet(enc=(8, 8, 8, 8, 8), dec=(4, 4, 8, 8, 8)).arch()), alpha=0.5)
    with pytest.raises(InputError, match="not found"):
        load_depth_predictor(tmp_path / "missing.pt")
    # checkpoint claims one architecture but holds weights of another
    other = DepthNet(enc=(8, 8, 8, 8, 8), dec=(4, 4, 8, 8, 8))
    save_checkpoint(tmp_path / "bad.pt", other, None, arch=net.arch())
    with pytest.raises(InputError, match="bad.pt.*another size"):
        load_depth_predictor(tmp_path / "bad.pt")
    save_checkpoint(tmp_path / "flow.pt", torch.nn.Linear(2, 2), None, arch={"name": "flownet"})
    with pytest.raises(InputError, match="not a depth"):
        load_depth_predictor(tmp_path / "flow.pt")


def test_synth_samples_mask_or_supervise_sky_as_far():
    from types import SimpleNamespace

    from hybrid_vo.frontend.depth_data import synth_samples

    depth = np.full((6, 8), 10.0, np.float32)
    depth[:2] = 0.0                                    # sky: no depth in the export
    class OneFrame:
        intrinsics = SimpleNamespace(fx=200.0)

        def __len__(self):
            return 1

        def depth(self, i):
            return depth

        def image(self, i):
            return np.zeros((6, 8, 3), np.uint8)

    seq = OneFrame()
    masked, = synth_samples(seq, f0=100.0)
    assert not masked["valid"][0, :2].any() and masked["valid"][0, 2:].all()
    np.testing.assert_allclose(masked["q_gt"][0, 2:], 200.0 / (100.0 * 10.0))
    far, = synth_samples(seq, f0=100.0, far_q=0.01)
    assert far["valid"].all()
    np.testing.assert_allclose(far["q_gt"][0, :2], 0.01)
    np.testing.assert_allclose(far["q_gt"][0, 2:], 0.2)


def test_resnet_encoder_with_confidence_shapes_and_arch_roundtrip():
    net = DepthNet(**TINY, encoder="resnet", blocks=(1, 1, 1, 1), conf=True).eval()
    with torch.no_grad():
        outs = net(torch.rand(1, 3, 64, 128))
    # two inverse depths (left, right view) and one log expected relative error
    assert [tuple(o.shape) for o in outs] == [(1, 3, 64, 128), (1, 3, 32, 64), (1, 3, 16, 32), (1, 3, 8, 16)]
    assert float(outs[0][:, :2].min()) >= 1 / 100.0 - 1e-6
    arch = net.arch()
    assert (arch["encoder"], arch["blocks"], arch["conf"]) == ("resnet", [1, 1, 1, 1], True)
    assert DepthNet.from_arch(arch).arch() == arch
    # a compact net without confidence keeps the arch of older checkpoints (they still load)
    assert set(DepthNet(**TINY).arch()) == {"name", "enc", "dec", "n_scales", "out_ch", "min_depth",
                                             "max_depth", "f0"}
    with pytest.raises(ValueError, match="encoder"):
        DepthNet(**TINY, encoder="vgg")


def test_laplacian_nll_is_least_at_the_true_error_and_leaves_depth_alone():
    from hybrid_vo.frontend.losses import laplacian_relative_nll

    q_gt = torch.full((1, 1, 4, 4), 0.1)
    q = (q_gt * 1.2).requires_grad_()           # 20 % relative error everywhere
    valid = torch.ones_like(q_gt, dtype=torch.bool)
    scales = [0.05, 0.1, 0.2, 0.4, 0.8]
    nll = [float(laplacian_relative_nll(q, torch.full_like(q_gt, np.log(b)), q_gt, valid)) for b in scales]
    assert int(np.argmin(nll)) == 2            # r / b + log b is least at b = r
    log_b = torch.zeros_like(q_gt, requires_grad=True)
    laplacian_relative_nll(q, log_b, q_gt, valid).backward()
    assert q.grad is None and float(log_b.grad.abs().sum()) > 0


def test_predictor_and_depth_source_give_a_confidence_only_with_the_channel():
    from hybrid_vo.frontend.depth import confidence_from_error
    from hybrid_vo.frontend.depth_source import DepthSource

    torch.manual_seed(0)
    intr = Intrinsics(60.0, 60.0, 64.0, 32.0, 128, 64)
    img = (np.random.default_rng(0).random((64, 128, 3)) * 255).astype(np.uint8)
    with_conf = DepthPredictor(DepthNet(**TINY, conf=True), size=(128, 64))
    d, err = with_conf.predict_with_error(img, intr)
    assert d.shape == err.shape == (64, 128) and np.all(err > 0)
    np.testing.assert_allclose(d, with_conf.predict(img, intr))
    assert DepthPredictor(DepthNet(**TINY), size=(128, 64)).predict_with_error(img, intr)[1] is None
    c = confidence_from_error(np.array([0.0, 0.0693, 0.5]))
    np.testing.assert_allclose(c, [1.0, 0.5, np.exp(-5)], rtol=1e-3)

    class Seq:
        name, camera, stereo, intrinsics = "t", 2, None, intr

        def image(self, i):
            return img

    src = DepthSource(Seq(), "learned", predictor=with_conf)
    depth, conf = src.with_confidence(0)
    np.testing.assert_allclose(depth, d)
    np.testing.assert_allclose(conf, confidence_from_error(err))


def test_block_depth_source_serves_each_frame_from_its_block():
    from hybrid_vo.frontend.depth_source import BlockDepthSource

    class Const:
        kind, seq = "learned", None

        def __init__(self, v):
            self.v = v

        def with_confidence(self, i, image=None):
            return np.full((2, 3), self.v, np.float32), None

        def __call__(self, i, image=None):
            return self.with_confidence(i, image)[0]

    src = BlockDepthSource([(0, Const(1.0)), (5, Const(2.0)), (9, Const(3.0))])
    assert [float(src(i)[0, 0]) for i in (0, 4, 5, 8, 9, 40)] == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
    assert src.kind == "learned" and src.with_confidence(6)[1] is None
    for bad in ([], [(1, Const(1.0))], [(0, Const(1.0)), (0, Const(2.0))]):
        with pytest.raises(ValueError, match="start at frame 0"):
            BlockDepthSource(bad)
