"""The networks on ONNX Runtime: exported once per weights file (cached by its digest), run on
the CPU when the ``onnxruntime`` package is installed, torch otherwise.

    path = cached_onnx(module, example, weights_file, tag="depth-320x96")
    run = OrtRunner(path, threads=1)
    out = run(x)                     # (1, C, H, W) float32 numpy in, list of outputs out

A module of several inputs is exported with ``input_names`` and called with as many arrays, in
that order; ``dynamic_batch`` lets the first axis of every input vary.

The cache lives in ``$HYBRID_VO_CACHE/onnx`` (default ``~/.cache/hybrid-vo/onnx``), one file
per (weights digest, tag); it is written atomically, so an interrupted export leaves nothing.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.io.paths import cache_dir
from hybrid_vo.training.checkpoint import file_digest

BACKENDS = ("auto", "torch", "onnxruntime")
OPSET = 17


def have_onnxruntime() -> bool:
    """ONNX Runtime and the onnx package (torch's exporter writes through it) importable."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_backend(backend: str, device: str = "cpu") -> str:
    """"torch" or "onnxruntime" for a backend choice ("auto": ONNX Runtime when installed);
    a network on another device than the CPU runs in torch whatever the choice (the ONNX
    runner is CPU only)."""
    if backend not in BACKENDS:
        raise InputError(f"inference backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if device != "cpu":
        return "torch"
    if backend == "auto":
        return "onnxruntime" if have_onnxruntime() else "torch"
    if backend == "onnxruntime" and not have_onnxruntime():
        raise InputError("inference backend onnxruntime: the onnxruntime and onnx packages are not "
                         "both installed (pip install onnxruntime onnx, or use backend torch)")
    return backend


def onnx_cache_dir() -> Path:
    """$HYBRID_VO_CACHE/onnx, else ~/.cache/hybrid-vo/onnx."""
    return cache_dir("onnx")


def cached_onnx(module, example, weights_file: str | Path, tag: str, cache_dir: Path | None = None,
                input_names: tuple[str, ...] = ("input",), dynamic_batch: bool = False) -> Path:
    """The ONNX file of ``module`` (a torch module in eval mode, traced on the tuple
    ``example``, one tensor per name of ``input_names``) for the weights in ``weights_file``:
    exported on the first call, read from the cache afterwards. ``dynamic_batch``: the first
    axis of each input (and output) may differ from the example's."""
    import warnings

    import torch

    out = (cache_dir or onnx_cache_dir()) / f"{Path(weights_file).stem}-{file_digest(weights_file)[:16]}-{tag}.onnx"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    module = module.eval()
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")      # the TorchScript exporter's deprecation notice
            axes = {name: {0: "batch"} for name in input_names} if dynamic_batch else None
            torch.onnx.export(module, tuple(example), str(tmp), input_names=list(input_names),
                              opset_version=OPSET, dynamic_axes=axes, dynamo=False)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


class OrtRunner:
    """An ONNX Runtime session on the CPU with ``threads`` intra-op threads; calling it with
    one float32 array per model input (in the model's order) returns the list of outputs
    (numpy)."""

    def __init__(self, path: str | Path, threads: int = 1):
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = max(1, int(threads))
        so.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])
        except Exception as exc:   # a truncated or foreign file
            raise InputError(f"ONNX Runtime cannot load the model ({exc})", path) from None
        self.inputs = [i.name for i in self.session.get_inputs()]

    def __call__(self, *xs: np.ndarray) -> list[np.ndarray]:
        if len(xs) != len(self.inputs):
            raise ValueError(f"the model takes {len(self.inputs)} inputs ({', '.join(self.inputs)}), got {len(xs)}")
        return self.session.run(None, {name: np.ascontiguousarray(x, dtype=np.float32)
                                       for name, x in zip(self.inputs, xs)})


__all__ = ["BACKENDS", "have_onnxruntime", "resolve_backend", "onnx_cache_dir", "cached_onnx", "OrtRunner"]
