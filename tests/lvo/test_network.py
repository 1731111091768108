"""Network shapes at 320x96 for the 3D model and the 2D ablation."""
import pytest
import torch

from hybrid_vo.lvo.network import LVOArch, LVONet, normalise_inputs


@pytest.mark.parametrize("variant,depth_inputs", [("3d", "fz+invdepth"), ("3d", "fz"), ("2d", "fz")])
def test_shapes_320x96(variant, depth_inputs):
    arch = LVOArch(variant=variant, depth_inputs=depth_inputs, width=0.25)
    net = LVONet(arch)
    assert arch.feature_hw == (6, 20)
    f3d = torch.randn(2, 3, 96, 320)
    dk = torch.rand(2, 1, 96, 320)
    flow_in, depth_in = normalise_inputs(f3d, dk, arch)
    assert flow_in.shape == (2, 2, 96, 320)
    if variant == "2d":
        assert depth_in is None and net.depth_stream is None
    else:
        assert depth_in.shape == (2, arch.depth_in_channels, 96, 320)
    trans, rot = net(flow_in, depth_in)
    assert trans.shape == (2, 6) and rot.shape == (2, 3)
    assert net.squeeze[0].out_channels == arch.stream_channels[-1] // 4


def test_paper_width_layers():
    net = LVONet(LVOArch())
    convs = [m for m in net.flow_stream if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [64, 128, 256, 512]
    assert all(c.kernel_size == (3, 3) and c.stride == (2, 2) for c in convs)
    assert not any(isinstance(m, (torch.nn.MaxPool2d, torch.nn.AvgPool2d)) for m in net.modules())
    assert net.squeeze[0].in_channels == 1024 and net.squeeze[0].out_channels == 128
    lin = [m for m in net.trans_head if isinstance(m, torch.nn.Linear)]
    assert [l.in_features for l in lin] == [128 * 6 * 20, 128, 128] and lin[-1].out_features == 6
    assert [m for m in net.rot_head if isinstance(m, torch.nn.Linear)][-1].out_features == 3


def test_wrong_input_size_rejected():
    net = LVONet(LVOArch(width=0.25))
    with pytest.raises(ValueError):
        net(torch.zeros(1, 2, 48, 160), torch.zeros(1, 2, 48, 160))
    with pytest.raises(ValueError):
        net(torch.zeros(1, 2, 96, 320))  # 3D model without the depth stream


def test_arch_roundtrip():
    a = LVOArch(variant="2d", width=0.5)
    assert LVOArch.from_dict(a.to_dict()) == a
    with pytest.raises(ValueError):
        LVOArch(variant="4d")


def test_bf16_conv_streams_close_to_fp32():
    torch.manual_seed(0)
    net = LVONet(LVOArch(width=0.125))
    x, d = torch.randn(2, 2, 96, 320), torch.randn(2, 2, 96, 320)
    ref = net(x, d)
    net.conv_bf16 = True
    out = net(x, d)
    assert out[0].dtype == torch.float32
    for a, b in zip(ref, out):
        assert torch.allclose(a, b, atol=5e-3 + 0.05 * a.abs().max().item())
