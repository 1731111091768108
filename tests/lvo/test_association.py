"""3D flow association: hand-computed case, filling, NaN handling, gradients."""
import numpy as np
import pytest
import torch

from hybrid_vo.lvo.association import FlowAssociation3D, associate_3d_flow, pull_push_fill

H, W = 12, 16


def _linear_inv_depth(dtype=torch.float64):
    ys, xs = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij")
    return (0.1 + 0.01 * xs + 0.002 * ys)[None, None]


def test_constant_shift_matches_hand_computation():
    du, dv = 1.5, 0.25
    flow = torch.zeros(1, 2, H, W, dtype=torch.float64)
    flow[:, 0], flow[:, 1] = du, dv
    dk = torch.full((1, 1, H, W), 0.05, dtype=torch.float64)
    dk1 = _linear_inv_depth()
    out = FlowAssociation3D()(flow, dk, dk1)
    ys, xs = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    expected = 0.1 + 0.01 * (xs + du) + 0.002 * (ys + dv) - 0.05
    inside = (xs + du <= W - 1) & (ys + dv <= H - 1)
    assert torch.equal(out.valid[0, 0], inside)
    np.testing.assert_allclose(out.flow3d[0, 2][inside].numpy(), expected[inside].numpy(), atol=1e-12)
    # the flowed target leaves the image in the last 2 columns and the last row
    n_out = 2 * H + W - 2
    assert out.fill_fraction.item() == pytest.approx(n_out / (H * W))
    # F_XY passes through unchanged; filled values stay within the range of valid ones
    assert torch.equal(out.flow3d[:, :2], flow)
    filled = out.flow3d[0, 2][~inside]
    valid_vals = out.flow3d[0, 2][inside]
    assert torch.isfinite(filled).all()
    assert filled.min() >= valid_vals.min() - 1e-9 and filled.max() <= valid_vals.max() + 1e-9


def test_zero_flow_same_depth_gives_zero_depth_flow():
    flow = torch.zeros(2, 2, H, W)
    d = torch.rand(2, 1, H, W) + 0.01
    out = associate_3d_flow(flow, d, d)
    assert out.flow3d.shape == (2, 3, H, W)
    assert torch.allclose(out.flow3d[:, 2], torch.zeros(2, H, W), atol=1e-6)
    assert torch.all(out.fill_fraction == 0)


def test_invalid_depth_is_filled_and_counted():
    flow = torch.zeros(1, 2, H, W)
    flow[:, 0] = 0.5  # half a pixel: each sample needs two neighbours
    dk = torch.full((1, 1, H, W), 0.2)
    dk1 = torch.full((1, 1, H, W), 0.25)
    dk1[0, 0, 4:6, 5] = 0.0          # invalid in k+1: pixels x=4 and x=5 sample it
    dk1[0, 0, 8, 9] = float("nan")   # NaN counts as invalid
    dk[0, 0, 0, 0] = float("nan")    # invalid in k
    out = associate_3d_flow(flow, dk, dk1)
    v = out.valid[0, 0]
    assert not v[4, 4] and not v[4, 5] and not v[5, 4] and not v[5, 5]
    assert not v[8, 8] and not v[8, 9] and not v[0, 0]
    assert not v[:, W - 1].any()     # x + 0.5 > W - 1
    n_bad = 4 + 2 + 1 + H
    assert out.fill_fraction.item() == pytest.approx(n_bad / (H * W))
    # constant field: every filled value equals the valid one
    assert torch.allclose(out.flow3d[0, 2], torch.full((H, W), 0.05), atol=1e-6)
    assert torch.isfinite(out.flow3d).all()


def test_pull_push_fill_all_invalid_is_zero_and_valid_untouched():
    x = torch.randn(1, 1, 7, 9)
    none = torch.zeros_like(x, dtype=torch.bool)
    assert torch.equal(pull_push_fill(x, none), torch.zeros_like(x))
    m = torch.rand_like(x) > 0.7
    y = pull_push_fill(x, m)
    assert torch.equal(y[m], x[m]) and torch.isfinite(y).all()


def test_gradients_flow_to_flow_and_depths():
    torch.manual_seed(0)
    flow = (torch.randn(1, 2, 6, 7, dtype=torch.float64) * 0.7).requires_grad_()
    dk = (torch.rand(1, 1, 6, 7, dtype=torch.float64) + 0.1).requires_grad_()
    dk1 = (torch.rand(1, 1, 6, 7, dtype=torch.float64) + 0.1).requires_grad_()
    out = associate_3d_flow(flow, dk, dk1)
    assert 0 < out.fill_fraction.item() < 1
    (out.flow3d[:, 2] ** 2).sum().backward()
    for t in (flow, dk, dk1):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0
    # analytic gradient w.r.t. D_{k+1} (filled pixels included) matches finite differences
    f = flow.detach()
    assert torch.autograd.gradcheck(lambda b: associate_3d_flow(f, dk.detach(), b).flow3d[:, 2],
                                    (dk1.detach().requires_grad_(),), eps=1e-6, atol=1e-5)


def test_shape_errors():
    with pytest.raises(ValueError):
        associate_3d_flow(torch.zeros(1, 3, 4, 4), torch.ones(1, 1, 4, 4), torch.ones(1, 1, 4, 4))
    with pytest.raises(ValueError):
        associate_3d_flow(torch.zeros(1, 2, 4, 4), torch.ones(1, 1, 4, 5), torch.ones(1, 1, 4, 4))
