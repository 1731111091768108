import numpy as np
import pytest
import torch

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.flow import make_flow_estimator
from hybrid_vo.frontend.flow_net import FlowNet, correlation, load_flow_net, warp_features
from hybrid_vo.frontend.flow_train import FlowTrainConfig, export_flow_weights, make_step_fn
from hybrid_vo.training import save_checkpoint

TINY = dict(feat=(4, 8, 8, 8), radius=2, est=(8, 8, 8))


def test_correlation_peaks_at_shift():
    torch.manual_seed(0)
    f1 = torch.randn(1, 8, 10, 12)
    f2 = torch.roll(f1, shifts=(1, -2), dims=(2, 3))  # f2(y + 1, x - 2) = f1(y, x)
    c = correlation(f1, f2, 2)
    idx = c[0, :, 3:7, 3:9].mean((1, 2)).argmax().item()
    dy, dx = idx // 5 - 2, idx % 5 - 2
    assert (dy, dx) == (1, -2)


def test_warp_features_identity_and_shift():
    f = torch.arange(2 * 6 * 8, dtype=torch.float32).view(1, 2, 6, 8)
    assert torch.allclose(warp_features(f, torch.zeros(1, 2, 6, 8)), f)
    flow = torch.zeros(1, 2, 6, 8)
    flow[:, 0] = 1.0
    w = warp_features(f, flow)
    assert torch.allclose(w[..., :-1], f[..., 1:])


def test_flownet_shapes_zero_init_and_learns_a_translation():
    torch.manual_seed(0)
    net = FlowNet(**TINY)
    x1 = torch.rand(2, 3, 32, 64)
    with torch.no_grad():
        outs = net(x1, x1)
    assert [tuple(o.shape) for o in outs] == [(2, 2, 32, 64), (2, 2, 8, 16), (2, 2, 4, 8), (2, 2, 2, 4)]
    assert float(outs[0].abs().max()) == 0.0  # zero-initialised output layers
    # overfit: a smooth texture moving by (+2, 0)
    import cv2

    rng = np.random.default_rng(0)
    tex = cv2.resize(rng.random((12, 20)).astype(np.float32), (80, 32), interpolation=cv2.INTER_CUBIC)
    img1 = torch.from_numpy(np.repeat(tex[None, :, 8:72][None], 3, 1)).float()
    img2 = torch.from_numpy(np.repeat(tex[None, :, 6:70][None], 3, 1)).float()  # img2(x+2) = img1(x)
    gt = torch.zeros(1, 2, 32, 64)
    gt[:, 0] = 2.0
    cfg = FlowTrainConfig(w_photo=0.0)
    step = make_step_fn(cfg)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    batch = {"synth": {"img1": img1, "img2": img2, "flow": gt}}
    first = None
    for _ in range(40):
        loss, logs = step(net, batch)
        first = first if first is not None else logs["epe"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert logs["epe"] < 0.5 * first


def test_load_flow_net_and_learned_estimator(tmp_path):
    net = FlowNet(**TINY)
    p = save_checkpoint(tmp_path / "f.pt", net, None, arch=net.arch())
    shipped = export_flow_weights(p, tmp_path / "ship.pt")
    est = make_flow_estimator("learned", path=shipped)
    img = (np.random.default_rng(0).random((40, 70, 3)) * 255).astype(np.uint8)  # not /16: padded
    flow = est(img, img)
    assert flow.shape == (40, 70, 2) and flow.dtype == np.float32
    with pytest.raises(InputError, match="not found"):
        load_flow_net(tmp_path / "none.pt")
    save_checkpoint(tmp_path / "other.pt", FlowNet(feat=(4, 8, 8, 16), radius=2, est=(8, 8, 8)), None,
                    arch=net.arch())
    with pytest.raises(InputError, match="other.pt.*another size"):
        load_flow_net(tmp_path / "other.pt")


def test_learned_flow_that_does_not_track_motion_is_said(tmp_path, caplog):
    """A network at its zero initialisation reads no motion: loading it says so; DIS reads
    the self-test's shift."""
    import logging

    from hybrid_vo.frontend.flow import SELF_TEST_SHIFT_PX, DISFlow, shift_response

    assert shift_response(DISFlow()) == pytest.approx(SELF_TEST_SHIFT_PX, abs=0.3)
    net = FlowNet(**TINY)
    shipped = export_flow_weights(save_checkpoint(tmp_path / "f.pt", net, None, arch=net.arch()),
                                  tmp_path / "ship.pt")
    with caplog.at_level(logging.WARNING):
        est = make_flow_estimator("learned", path=shipped)
    assert abs(est.shift_read_px) < 0.5 and "do not track motion" in caplog.text
