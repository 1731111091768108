"""L-VO inference: flow + inverse depths -> relative pose and its 6x6 covariance.

    pred = load_lvo_predictor()               # shipped 3D model
    T_rel, cov = pred.predict(flow, inv_depth_k, inv_depth_k1)

``T_rel`` is camera k+1 in camera k (4x4, metres); ``cov`` is 6x6 in GTSAM Pose3 order
(rotation, translation), see :func:`hybrid_vo.lvo.bivariate.pose_covariance`. Inputs of any
resolution are associated at that resolution and resized to the network's 320x96 (flow
vectors scaled with the image).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.onnx_runtime import OrtRunner, cached_onnx, resolve_backend
from hybrid_vo.geometry.se3 import euler_zyx_to_matrix
from hybrid_vo.lvo.association import associate_3d_flow
from hybrid_vo.lvo.bivariate import Calibration, pose_covariance, xz_mean
from hybrid_vo.lvo.network import LVOArch, LVONet, normalise_inputs
from hybrid_vo.training.checkpoint import check_arch, load_checkpoint, read_checkpoint, save_checkpoint, unwrap

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
SHIPPED = {"3d": WEIGHTS_DIR / "lvo_3d.pt", "2d": WEIGHTS_DIR / "lvo_2d.pt"}
ARCH_NAME = "lvo"


def _resize_masked(x: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Resize (B, C, H, W) with area-like averaging; 0/NaN treated as invalid and ignored."""
    if tuple(x.shape[-2:]) == tuple(size_hw):
        return x
    m = (torch.isfinite(x) & (x > 0)).to(x.dtype)
    xv = torch.nan_to_num(x, nan=0.0) * m
    kw = dict(size=size_hw, mode="bilinear", align_corners=False, antialias=True)
    num, den = F.interpolate(xv, **kw), F.interpolate(m, **kw)
    return torch.where(den > 0.5, num / den.clamp_min(1e-6), torch.zeros_like(num))


def prepare_inputs(flow: torch.Tensor, inv_depth_k: torch.Tensor, inv_depth_k1: torch.Tensor,
                   arch: LVOArch) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """(B, 2, H, W) flow px, (B, 1, H, W) inverse depths -> normalised network inputs at
    ``arch.input_size`` (flow stream, depth stream or None) and the (B,) filled fraction."""
    assoc = associate_3d_flow(flow, inv_depth_k, inv_depth_k1)
    W, H = arch.input_size
    f3d, dk = assoc.flow3d, inv_depth_k
    if f3d.shape[-2:] != (H, W):
        sx, sy = W / f3d.shape[-1], H / f3d.shape[-2]
        kw = dict(size=(H, W), mode="bilinear", align_corners=False, antialias=True)
        f3d = F.interpolate(f3d, **kw)
        f3d = torch.cat([f3d[:, :1] * sx, f3d[:, 1:2] * sy, f3d[:, 2:]], dim=1)
        dk = _resize_masked(dk, (H, W))
    flow_in, depth_in = normalise_inputs(f3d, dk, arch)
    return flow_in, depth_in, assoc.fill_fraction


@dataclass
class LVOPrediction:
    """Raw outputs of a batch: trans (N, 6) head, euler (N, 3) rad (e_z, e_y, e_x),
    T_rel (N, 4, 4), cov (N, 6, 6), fill_fraction (N,)."""

    trans: np.ndarray
    euler: np.ndarray
    T_rel: np.ndarray
    cov: np.ndarray
    fill_fraction: np.ndarray


class LVOPredictor:
    """Wraps a trained :class:`LVONet` with its calibration.

    mean: "closed" (mu) or "sample" (mean of ``n_samples`` Gaussian draws, the paper's
    10000); the sample mean converges to mu, the closed form is exact and faster.
    """

    def __init__(self, model: LVONet, calib: Calibration | None = None, mean: str = "closed",
                 n_samples: int = 10000, device: str = "cpu", seed: int = 0, depth_input: str = "raw",
                 runner=None):
        """runner: None (torch) or a callable taking the normalised inputs as float32 arrays
        (flow stream, then depth stream for the 3D model) and returning [trans, rot], e.g. an
        :class:`~hybrid_vo.frontend.onnx_runtime.OrtRunner` of the model."""
        if mean not in ("closed", "sample"):
            raise InputError(f"mean must be 'closed' or 'sample', got {mean!r}")
        # channels-last convolutions: faster on CPU (oneDNN), the same numbers to float rounding
        self.model = model.to(device).eval().to(memory_format=torch.channels_last)
        self.arch = model.arch
        self.calib = calib or Calibration()
        self.mean = mean
        self.n_samples = int(n_samples)
        self.device = device
        self.rng = np.random.default_rng(seed)
        # the depth it was trained on: "raw" (the depth source's) or "road" (road-rescaled)
        self.depth_input = depth_input
        self.runner = runner

    @property
    def backend(self) -> str:
        return "torch" if self.runner is None else "onnxruntime"

    def _network(self, flow_in: torch.Tensor, depth_in: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's (trans, rot) heads on the normalised inputs, by the chosen engine."""
        if self.runner is not None:
            xs = [flow_in.numpy()] + ([] if depth_in is None else [depth_in.numpy()])
            trans, rot = self.runner(*xs)
            return torch.from_numpy(trans), torch.from_numpy(rot)
        cl = torch.channels_last
        return self.model(flow_in.contiguous(memory_format=cl),
                          None if depth_in is None else depth_in.contiguous(memory_format=cl))

    # -- input checks ------------------------------------------------------------------
    @staticmethod
    def _check(flow: np.ndarray, dk: np.ndarray, dk1: np.ndarray) -> None:
        if flow.ndim != 4 or flow.shape[-1] != 2:
            raise InputError(f"flow must be (H, W, 2) (or (N, H, W, 2)), got {flow.shape}")
        if dk.shape != flow.shape[:-1] or dk1.shape != flow.shape[:-1]:
            raise InputError(f"inverse depths must be {flow.shape[1:-1]} like the flow, got "
                             f"{dk.shape[1:]} and {dk1.shape[1:]}")
        if not np.all(np.isfinite(flow)):
            raise InputError("flow holds NaN or infinite values")
        if np.any(dk[np.isfinite(dk)] < 0) or np.any(dk1[np.isfinite(dk1)] < 0):
            raise InputError("inverse depth must be >= 0 (0 or NaN = invalid)")

    @torch.no_grad()
    def predict_batch(self, flows: np.ndarray, inv_depth_k: np.ndarray, inv_depth_k1: np.ndarray,
                      batch_size: int = 64) -> LVOPrediction:
        """flows (N, H, W, 2) px, inverse depths (N, H, W) 1/m -> :class:`LVOPrediction`."""
        flows = np.asarray(flows, dtype=np.float32)
        dk = np.asarray(inv_depth_k, dtype=np.float32)
        dk1 = np.asarray(inv_depth_k1, dtype=np.float32)
        self._check(flows, dk, dk1)
        trans_l, rot_l, fill_l = [], [], []
        for s in range(0, len(flows), batch_size):
            fl = torch.from_numpy(flows[s:s + batch_size]).permute(0, 3, 1, 2).to(self.device)
            a = torch.from_numpy(dk[s:s + batch_size, None]).to(self.device)
            b = torch.from_numpy(dk1[s:s + batch_size, None]).to(self.device)
            flow_in, depth_in, fill = prepare_inputs(fl, a, b, self.arch)
            trans, rot = self._network(flow_in, depth_in)
            trans_l.append(trans.double().cpu().numpy())
            rot_l.append(rot.double().cpu().numpy())
            fill_l.append(fill.cpu().numpy())
        trans = np.concatenate(trans_l)
        euler = np.deg2rad(np.concatenate(rot_l))
        xz = np.stack([xz_mean(t, self.mean, self.n_samples, self.rng) for t in trans])
        t = np.stack([xz[:, 0], trans[:, 5], xz[:, 1]], axis=1)
        R = euler_zyx_to_matrix(euler)
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = t
        cov = np.stack([pose_covariance(trans[i], euler[i], R[i], self.calib) for i in range(len(t))])
        return LVOPrediction(trans, euler, T, cov, np.concatenate(fill_l))

    def predict(self, flow: np.ndarray, inv_depth_k: np.ndarray, inv_depth_k1: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """flow (H, W, 2) px k -> k+1, inverse depths (H, W) 1/m (0/NaN invalid) ->
        (T_rel (4, 4), cov (6, 6) in GTSAM Pose3 order)."""
        flow = np.asarray(flow)
        if flow.ndim != 3:
            raise InputError(f"flow must be (H, W, 2), got {flow.shape}")
        p = self.predict_batch(flow[None], np.asarray(inv_depth_k)[None], np.asarray(inv_depth_k1)[None])
        return p.T_rel[0], p.cov[0]


# -- checkpoints (hybrid_vo.training.checkpoint format) ----------------------------------

def lvo_arch_dict(arch: LVOArch) -> dict:
    """The ``arch`` record of an L-VO checkpoint (compared on load)."""
    return {"name": ARCH_NAME, **arch.to_dict()}


def save_lvo_checkpoint(path: str | Path, model: LVONet, calib: Calibration | None = None,
                        meta: dict | None = None, config=None, half: bool = False,
                        optimizer=None, epoch: int = 0, quantize: str | None = None) -> Path:
    """Write weights + architecture + calibration atomically (fp16 weights with ``half``,
    per-row int8 matrices with ``quantize="int8"``, as shipped)."""
    extra = {"calibration": (calib or Calibration()).to_dict(), "meta": meta or {}}
    return save_checkpoint(path, model, optimizer, epoch, config, lvo_arch_dict(unwrap(model).arch),
                           extra, half=half, quantize=quantize)


def flush_denormals(model) -> int:
    """Set the model's subnormal float weights to zero (in place); returns how many there were.
    Long training with weight decay leaves some (84 832 in the 24 000-step scale run), and
    subnormal arithmetic made that float32 checkpoint's inference 1.4x slower on this CPU; the
    values are below 1.2e-38, so the outputs do not change."""
    import torch

    n = 0
    with torch.no_grad():
        for t in model.state_dict().values():
            if t.is_floating_point():
                sub = (t.abs() < torch.finfo(t.dtype).tiny) & (t != 0)
                n += int(sub.sum())
                t[sub] = 0
    return n


def load_lvo_checkpoint(path: str | Path, expect_arch: LVOArch | None = None
                        ) -> tuple[LVONet, Calibration, dict]:
    """Read an L-VO checkpoint -> (model, calibration, checkpoint dict). InputError when the
    file is no L-VO checkpoint, its architecture differs from ``expect_arch``, or the weights
    do not fit."""
    ck = read_checkpoint(path)
    found = dict(ck.get("arch") or {})
    if found.get("name") != ARCH_NAME:
        raise InputError(f"not an L-VO checkpoint (architecture {found.get('name', '<none>')!r}, "
                         f"expected {ARCH_NAME!r})", path)
    if expect_arch is not None:
        check_arch(path, found, lvo_arch_dict(expect_arch))
    try:
        arch = LVOArch.from_dict({k: v for k, v in found.items() if k != "name"})
    except (TypeError, KeyError, ValueError) as exc:
        raise InputError(f"malformed L-VO architecture record ({exc})", path) from None
    model = LVONet(arch)
    load_checkpoint(path, expected_arch=found, model=model, ckpt=ck)
    flush_denormals(model)
    cal = (ck.get("extra") or {}).get("calibration")
    return model, (Calibration.from_dict(cal) if cal else Calibration()), ck


def lvo_onnx_runner(model: LVONet, weights_file: str | Path):
    """An :class:`~hybrid_vo.frontend.onnx_runtime.OrtRunner` of ``model`` (exported once per
    weights file, cached; any batch size), with as many threads as torch has now."""
    W, H = model.arch.input_size
    names, example = ("flow",), (torch.zeros(1, 2, H, W),)
    if model.depth_stream is not None:
        names, example = names + ("depth",), example + (torch.zeros(1, model.arch.depth_in_channels, H, W),)
    path = cached_onnx(model.float().eval(), example, weights_file, tag=f"lvo-{W}x{H}", input_names=names,
                       dynamic_batch=True)
    return OrtRunner(path, threads=torch.get_num_threads())


def load_lvo_predictor(path: str | Path | None = None, variant: str = "3d",
                       expect_arch: LVOArch | None = None, backend: str = "torch", **kwargs) -> LVOPredictor:
    """Predictor from a checkpoint; ``path=None`` loads the shipped ``lvo_<variant>.pt``.
    backend: "torch", "onnxruntime" (exported once, cached by the weights' digest) or "auto"
    (ONNX Runtime when installed and the model runs in float32); on another device than the
    CPU it is torch (:func:`~hybrid_vo.frontend.onnx_runtime.resolve_backend`)."""
    if path is None:
        if variant not in SHIPPED:
            raise InputError(f"variant must be one of {sorted(SHIPPED)}, got {variant!r}")
        path = SHIPPED[variant]
    model, calib, ck = load_lvo_checkpoint(path, expect_arch)
    depth_input = ((ck.get("config") or {}).get("data") or {}).get("depth_input", "raw")
    engine = resolve_backend(backend, kwargs.get("device", "cpu"))
    if engine == "onnxruntime" and backend == "auto" and model.conv_bf16:
        engine = "torch"      # the export is float32: a bfloat16 model stays in torch
    runner = lvo_onnx_runner(model, path) if engine == "onnxruntime" else None
    return LVOPredictor(model, calib, depth_input=depth_input, runner=runner, **kwargs)
