"""Predictor: shapes, pose/covariance conventions, checkpoints and their arch check."""
import numpy as np
import pytest
import torch

from hybrid_vo.errors import InputError
from hybrid_vo.lvo.bivariate import Calibration
from hybrid_vo.lvo.network import LVOArch, LVONet
from hybrid_vo.lvo.predictor import (LVOPredictor, load_lvo_checkpoint, load_lvo_predictor,
                                     save_lvo_checkpoint)

ARCH = LVOArch(width=0.125)


def _inputs(h=96, w=320, seed=0):
    rng = np.random.default_rng(seed)
    flow = rng.normal(0, 2, (h, w, 2)).astype(np.float32)
    d = rng.uniform(0.02, 0.3, (h, w)).astype(np.float32)
    return flow, d, d * 1.02


@pytest.fixture(scope="module")
def predictor():
    torch.manual_seed(0)
    return LVOPredictor(LVONet(ARCH), Calibration(1e-4, (1e-6, 2e-6, 3e-6), 1.0))


def test_predict_pose_and_covariance(predictor):
    T, cov = predictor.predict(*_inputs())
    assert T.shape == (4, 4) and cov.shape == (6, 6)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_other_resolution_and_batch(predictor):
    flow, a, b = _inputs(192, 640)
    p = predictor.predict_batch(np.stack([flow, flow]), np.stack([a, a]), np.stack([b, b]))
    assert p.T_rel.shape == (2, 4, 4) and p.cov.shape == (2, 6, 6) and p.fill_fraction.shape == (2,)
    np.testing.assert_allclose(p.T_rel[0], p.T_rel[1])


def test_sample_mean_close_to_closed(predictor):
    s = LVOPredictor(predictor.model, predictor.calib, mean="sample", n_samples=10000)
    T1, _ = predictor.predict(*_inputs())
    T2, cov = s.predict(*_inputs())
    sd = np.sqrt(np.diag(cov)[3:])
    assert np.all(np.abs(T1[:3, 3] - T2[:3, 3]) <= 5 * sd / 100 + 1e-12)


def test_bad_inputs(predictor):
    flow, a, b = _inputs()
    with pytest.raises(InputError):
        predictor.predict(flow[..., :1], a, b)
    with pytest.raises(InputError):
        predictor.predict(flow, a[:-1], b)
    flow[3, 3, 0] = np.nan
    with pytest.raises(InputError):
        predictor.predict(flow, a, b)


def test_checkpoint_roundtrip_and_arch_mismatch(tmp_path, predictor):
    path = tmp_path / "lvo.pt"
    save_lvo_checkpoint(path, predictor.model, predictor.calib, half=True)
    p2 = load_lvo_predictor(path)
    assert p2.calib == predictor.calib and p2.arch == ARCH
    T1, _ = predictor.predict(*_inputs())
    T2, _ = p2.predict(*_inputs())
    np.testing.assert_allclose(T1, T2, atol=1e-2)  # fp16 weights
    with pytest.raises(InputError, match="architecture"):
        load_lvo_predictor(path, expect_arch=LVOArch(width=0.125, variant="2d"))
    # a checkpoint of another network
    from hybrid_vo.training.checkpoint import save_checkpoint
    other = tmp_path / "other.pt"
    save_checkpoint(other, torch.nn.Linear(2, 2), arch={"name": "depthnet"})
    with pytest.raises(InputError, match="not an L-VO"):
        load_lvo_checkpoint(other)
    # an L-VO record whose weights do not fit (tampered)
    ck = torch.load(path, weights_only=True)
    ck["arch"]["width"] = 0.25
    torch.save(ck, tmp_path / "bad.pt")
    with pytest.raises(InputError, match="does not fit"):
        load_lvo_checkpoint(tmp_path / "bad.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError):
        load_lvo_predictor(tmp_path / "junk.pt")


@pytest.mark.parametrize("variant", ["3d", "2d"])
def test_shipped_weights(variant):
    from hybrid_vo.lvo.predictor import SHIPPED

    if not SHIPPED[variant].is_file():
        pytest.skip("no shipped L-VO weights")
    p = load_lvo_predictor(variant=variant)
    assert p.arch.variant == variant and p.arch.stream_channels == (64, 128, 256, 512)
    assert p.arch.input_size == (320, 96)
    T, cov = p.predict(*_inputs())
    assert np.all(np.isfinite(T)) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_subnormal_weights_are_flushed_on_loading(tmp_path):
    """A checkpoint with subnormal weights (slow on CPUs) loads with them set to zero and the
    same outputs."""
    import torch

    from hybrid_vo.lvo.network import LVOArch, LVONet
    from hybrid_vo.lvo.predictor import load_lvo_checkpoint, save_lvo_checkpoint

    net = LVONet(LVOArch(width=0.125, input_size=(64, 32)))
    with torch.no_grad():
        w = next(p for p in net.parameters() if p.dim() == 4)
        w.view(-1)[:50] = 1e-40
    save_lvo_checkpoint(tmp_path / "d.pt", net)
    model, _, _ = load_lvo_checkpoint(tmp_path / "d.pt")
    tiny = torch.finfo(torch.float32).tiny
    assert all(int(((t.abs() < tiny) & (t != 0)).sum()) == 0 for t in model.state_dict().values()
               if t.is_floating_point())
    x = torch.randn(1, 2, 32, 64), torch.randn(1, 2, 32, 64)
    net.eval(), model.eval()
    with torch.no_grad():
        for a, b in zip(net(*x), model(*x)):
            torch.testing.assert_close(a, b)


@pytest.mark.parametrize("arch", [ARCH, LVOArch(variant="2d", width=0.125), LVOArch(width=0.125, depth_inputs="fz")],
                         ids=["3d", "2d", "3d-fz"])
def test_onnxruntime_gives_the_pose_and_covariance_of_torch(tmp_path, monkeypatch, arch):
    pytest.importorskip("onnxruntime")
    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    torch.manual_seed(0)
    path = save_lvo_checkpoint(tmp_path / "lvo.pt", LVONet(arch), Calibration(1e-4, (1e-6, 2e-6, 3e-6), 1.0))
    ref = load_lvo_predictor(path, backend="torch")
    ort = load_lvo_predictor(path, backend="onnxruntime")
    assert (ref.backend, ort.backend) == ("torch", "onnxruntime")
    assert load_lvo_predictor(path, backend="auto").backend == "onnxruntime"
    flows, a, b = (np.stack(x) for x in zip(_inputs(seed=1), _inputs(seed=2)))   # a batch of two
    p_ref, p_ort = ref.predict_batch(flows, a, b), ort.predict_batch(flows, a, b)
    np.testing.assert_allclose(p_ort.trans, p_ref.trans, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(p_ort.T_rel, p_ref.T_rel, atol=1e-5)
    np.testing.assert_allclose(p_ort.cov, p_ref.cov, rtol=1e-3, atol=1e-12)
    assert not np.allclose(p_ort.T_rel[0], p_ort.T_rel[1])    # the batch's pairs stay apart
    assert len(list((tmp_path / "cache" / "onnx").glob("*.onnx"))) == 1   # exported once
