"""The depth network on ONNX Runtime: the same depth and confidence as torch, exported once
per weights file into the cache, and clear errors for unknown backends or broken files."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.depth import export_depth_weights, load_depth_predictor
from hybrid_vo.frontend.depth_net import DepthNet
from hybrid_vo.frontend.onnx_runtime import OrtRunner, have_onnxruntime, resolve_backend
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.training import save_checkpoint

pytestmark = pytest.mark.skipif(not have_onnxruntime(), reason="onnxruntime or onnx not installed")
TINY = dict(enc=(4, 8, 8, 8, 8), dec=(4, 4, 8, 8, 8))


def _weights(tmp_path, **kw):
    torch.manual_seed(0)
    net = DepthNet(**TINY, **kw)
    with torch.no_grad():   # BatchNorm statistics that are not the identity, as after training
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 2.0)
    ck = tmp_path / "ck.pt"
    save_checkpoint(ck, net, None, 0, {"data": {"size": [128, 64]}}, net.arch())
    return export_depth_weights(ck, tmp_path / "w.pt")


@pytest.mark.parametrize("kw", [dict(), dict(encoder="resnet", blocks=(1, 1, 1, 1), conf=True)])
def test_onnxruntime_gives_the_depth_and_confidence_of_torch(tmp_path, monkeypatch, kw):
    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    w = _weights(tmp_path, **kw)
    ref = load_depth_predictor(w, backend="torch")
    ort = load_depth_predictor(w, backend="onnxruntime")
    assert (ref.backend, ort.backend) == ("torch", "onnxruntime")
    intr = Intrinsics(60.0, 60.0, 64.0, 32.0, 128, 64)
    img = (np.random.default_rng(1).random((64, 128, 3)) * 255).astype(np.uint8)
    d_ref, e_ref = ref.predict_with_error(img, intr)
    d_ort, e_ort = ort.predict_with_error(img, intr)
    np.testing.assert_allclose(d_ort, d_ref, rtol=1e-4)
    if kw.get("conf"):
        np.testing.assert_allclose(e_ort, e_ref, rtol=1e-4)
    else:
        assert e_ort is None and e_ref is None
    assert load_depth_predictor(w, backend="auto").backend == "onnxruntime"


def test_export_is_cached_per_weights_file(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("HYBRID_VO_CACHE", str(cache))
    w = _weights(tmp_path)
    load_depth_predictor(w, backend="onnxruntime")
    files = sorted((cache / "onnx").glob("*.onnx"))
    assert len(files) == 1 and not list((cache / "onnx").glob(".*tmp"))
    stamp = files[0].stat().st_mtime_ns
    load_depth_predictor(w, backend="onnxruntime")
    assert files[0].stat().st_mtime_ns == stamp                   # read, not exported again
    (tmp_path / "b").mkdir()
    w2 = _weights(tmp_path / "b", conf=True)
    load_depth_predictor(w2, backend="onnxruntime")
    assert len(list((cache / "onnx").glob("*.onnx"))) == 2        # other weights, another file


def test_unknown_backend_and_broken_file_are_clear_errors(tmp_path):
    with pytest.raises(InputError, match="auto, torch, onnxruntime"):
        resolve_backend("tensorrt")
    assert resolve_backend("onnxruntime", "cuda") == resolve_backend("auto", "cuda") == "torch"   # CPU only
    with pytest.raises(InputError, match="auto, torch, onnxruntime"):
        resolve_backend("tensorrt", "cuda")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(InputError, match="bad.onnx"):
        OrtRunner(bad)
