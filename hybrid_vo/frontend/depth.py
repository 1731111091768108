"""Monocular metric depth from the learned network: :class:`DepthPredictor`.

The network (:class:`~hybrid_vo.frontend.depth_net.DepthNet`) runs at its training size
(320x96 by default): any input is resized to it with area averaging and the depth is resized
back (bilinear) to the input size. Its output q is inverse depth normalised to the reference
focal f0 (pixels at the network size); for a camera whose focal at the network size is
f = fx * net_width / image_width the metric depth is

    depth = (1 / q) * f / f0

so a camera with a different focal length (or a crop of another field of view) is handled
exactly, provided the principal point is near the image centre as in training.

Networks trained with a confidence channel (``net.conf``) also give, per pixel, the expected
relative depth error b (0.1 = the network expects to be 10 % off there):
:meth:`DepthPredictor.predict_with_error`; the confidence the map filters on is exp(-b / 0.1)
(1 where b = 0, 0.37 at 10 %).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.depth_net import DepthNet
from hybrid_vo.frontend.onnx_runtime import OrtRunner, cached_onnx, resolve_backend
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.training.checkpoint import interpolate_states, load_network, save_checkpoint

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "depth_kitti_320x96.pt"


def network_image(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) uint8 image as the depth network reads it: grey repeated to three channels,
    area-resized to ``size`` (w, h)."""
    import cv2

    im = np.asarray(img)
    if im.ndim == 2:
        im = np.repeat(im[..., None], 3, axis=2)
    if im.ndim != 3 or im.shape[2] != 3 or im.dtype != np.uint8:
        raise InputError(f"depth: image must be (H, W, 3) uint8, got {im.shape} {im.dtype}")
    w, h = size
    if im.shape[1] != w or im.shape[0] != h:
        im = cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA)
    return im


class DepthPredictor:
    """Metric depth (H, W) float32 from one RGB (or grey replicated) uint8 image."""

    def __init__(self, net: DepthNet, size: tuple[int, int] = (320, 96), device: str = "cpu", runner=None):
        """runner: None (torch) or a callable taking the (1, 3, h, w) float32 image and
        returning [the :func:`depth_head` output (1, C, h, w)], e.g. an
        :class:`~hybrid_vo.frontend.onnx_runtime.OrtRunner` of it."""
        import torch

        # channels-last convolutions: 20 % faster on this CPU (oneDNN), the same numbers to
        # float rounding
        self.net = net.to(device).eval().to(memory_format=torch.channels_last)
        self.size = (int(size[0]), int(size[1]))
        self.device = device
        self.runner = runner
        self._torch = torch

    @property
    def backend(self) -> str:
        return "torch" if self.runner is None else "onnxruntime"

    @property
    def f0(self) -> float:
        return self.net.f0

    @property
    def has_confidence(self) -> bool:
        return bool(getattr(self.net, "conf", False))

    def predict_inv_depth_normalised(self, img: np.ndarray) -> np.ndarray:
        """Normalised inverse depth q (h, w) at the network size, 1/m at focal f0."""
        return self._run(img)[0]

    def _run(self, img: np.ndarray) -> np.ndarray:
        """(C, h, w) float32 network output at scale 0: q, then (with conf) log b."""
        torch = self._torch
        im = network_image(img, self.size)
        x = torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1))).float().div_(255.0)[None]
        if self.runner is not None:
            return np.asarray(self.runner(x.numpy())[0][0], dtype=np.float32)
        with torch.no_grad():
            out = self.net(x.to(self.device).contiguous(memory_format=torch.channels_last))[0][0]
        return out[head_channels(self.net)].cpu().numpy().astype(np.float32)

    def predict(self, img: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
        """Metric z-depth (H, W) float32 in metres at the input image's size."""
        return self.predict_with_error(img, intrinsics)[0]

    def predict_with_error(self, img: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray | None]:
        """(depth (H, W) m, expected relative error (H, W) or None without a confidence channel),
        both float32 at the input image's size."""
        import cv2

        H, W = img.shape[:2]
        if intrinsics.size != (W, H):
            raise InputError(f"depth: image is {W}x{H} but the intrinsics are for "
                             f"{intrinsics.width}x{intrinsics.height}")
        out = self._run(img)
        f_net = intrinsics.fx * self.size[0] / W
        depth = (1.0 / out[0]) * (f_net / self.f0)
        err = np.exp(np.clip(out[1], -7.0, 3.0)) if out.shape[0] > 1 else None
        if depth.shape != (H, W):
            depth = cv2.resize(depth, (W, H), interpolation=cv2.INTER_LINEAR)
            if err is not None:
                err = cv2.resize(err, (W, H), interpolation=cv2.INTER_LINEAR)
        return depth.astype(np.float32), (None if err is None else err.astype(np.float32))

    def predict_inv_depth(self, img: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
        """Metric inverse depth (H, W) float32 in 1/m."""
        return (1.0 / self.predict(img, intrinsics)).astype(np.float32)


def confidence_from_error(rel_error: np.ndarray, scale: float = 0.1) -> np.ndarray:
    """Confidence in [0, 1] of a depth pixel from its expected relative error (the network's
    confidence channel): exp(-rel_error / scale), so 0.5 at an expected error of 0.069."""
    return np.exp(-np.asarray(rel_error, dtype=np.float32) / float(scale)).astype(np.float32)


def load_depth_net(path: str | Path | None = None, device: str = "cpu") -> tuple[DepthNet, dict]:
    """The network and its checkpoint dict from ``path`` (None: the shipped weights)."""
    p = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not p.is_file():
        hint = " (the shipped depth weights are missing: train them with hybrid-vo train depth --recipe depth_kitti_320x96 --ship)" if path is None else ""
        raise InputError("depth weights not found" + hint, p)
    net, ck = load_network(p, DepthNet, "depthnet", "depth network")
    return net.to(device).eval(), ck


def head_channels(net: DepthNet) -> list[int]:
    """The output channels inference reads: the (left) inverse depth, then with a confidence
    channel its log expected relative error."""
    return [0, net.out_ch] if getattr(net, "conf", False) else [0]


def depth_head(net: DepthNet):
    """A torch module: image (1, 3, h, w) in [0, 1] -> the finest scale's
    :func:`head_channels` (1, C, h, w), what ONNX Runtime runs."""
    import torch

    class _Head(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net, self.keep = net, head_channels(net)

        def forward(self, x):
            return self.net(x)[0][:, self.keep]

    return _Head().eval()


def load_depth_predictor(path: str | Path | None = None, device: str = "cpu",
                         backend: str = "auto") -> DepthPredictor:
    """A :class:`DepthPredictor` from ``path`` or (None) the shipped weights
    hybrid_vo/weights/depth_kitti_320x96.pt. Missing or mismatching files: InputError.
    backend: "torch", "onnxruntime" (the network exported once to ONNX, cached by the weights'
    digest, run with as many threads as torch has now) or "auto" (ONNX Runtime when installed
    and the device is the CPU)."""
    import torch

    net, ck = load_depth_net(path, device)
    size = (ck.get("extra") or {}).get("size") or ((ck.get("config") or {}).get("data") or {}).get("size") or [320, 96]
    w, h = int(size[0]), int(size[1])
    runner = None
    if resolve_backend(backend, device) == "onnxruntime":
        net = net.float()
        onnx = cached_onnx(depth_head(net), (torch.zeros(1, 3, h, w),), Path(path) if path else DEFAULT_WEIGHTS,
                           tag=f"depth-{w}x{h}")
        runner = OrtRunner(onnx, threads=torch.get_num_threads())
    return DepthPredictor(net, size=(w, h), device=device, runner=runner)


def export_depth_weights(ckpt_path: str | Path, out_path: str | Path, metrics: dict | None = None,
                         start: str | Path | None = None, alpha: float = 1.0) -> Path:
    """Ship a training checkpoint: float16 weights, architecture, config and size only. With
    ``start`` (the checkpoint the run was fine-tuned from) the shipped weights are
    (1 - alpha) * start + alpha * ckpt (:func:`~hybrid_vo.training.checkpoint.interpolate_states`),
    recorded in the file's config as ``export``."""
    net, ck = load_depth_net(ckpt_path)
    if start is not None:
        base, _ = load_depth_net(start)
        if base.arch() != net.arch():
            raise InputError(f"cannot interpolate: {start} holds another architecture than {ckpt_path}")
        net.load_state_dict(interpolate_states(base.float().state_dict(), net.float().state_dict(), float(alpha)))
        ck = dict(ck, config=dict(ck.get("config") or {}, export={"start": str(start), "alpha": float(alpha)}))
    size = ((ck.get("config") or {}).get("data") or {}).get("size") or [320, 96]
    return save_checkpoint(out_path, net, None, ck.get("epoch", 0), ck.get("config"), net.arch(),
                           extra={"size": list(size), "metrics": metrics or {}}, half=True)


__all__ = ["DepthNet", "DepthPredictor", "confidence_from_error", "load_depth_predictor", "load_depth_net", "export_depth_weights"]
