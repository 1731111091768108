"""Checkpoints that record what they hold: architecture, config, epoch, weights, optimiser.

A checkpoint is a dict saved with ``torch.save``::

    {"format": "hybrid-vo-checkpoint", "version": 1, "arch": {...}, "config": {...},
     "epoch": int, "model": state_dict, "optimizer": state_dict | None, "extra": {...},
     "quantized": "int8"  # only for int8 shipped weights (dequantized on reading)}

``arch`` is a small JSON-able dict that fully determines the network's tensor shapes
(e.g. ``{"name": "depthnet", "base": 16, "in_ch": 3}``). :func:`load_checkpoint` refuses a
file whose ``arch`` differs from the expected one, or whose weights do not fit the model,
with an :class:`~hybrid_vo.errors.InputError` naming the file. Writes are atomic.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hybrid_vo.errors import InputError

FORMAT = "hybrid-vo-checkpoint"
VERSION = 1


def file_digest(path: str | Path) -> str:
    """First 12 hex digits of a file's SHA-1, "" when the file is missing: names a weights
    file's content, so caches and resumable results of other weights are never reused."""
    import hashlib

    p = Path(path)
    if not p.is_file():
        return ""
    h = hashlib.sha1()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def unwrap(model):
    """The bare module inside DistributedDataParallel / DataParallel wrappers."""
    return getattr(model, "module", model)


INT8_SUFFIX = ".__int8_scale"   # state-dict key of the per-row scale of an int8 tensor
INT8_MIN_NUMEL = 4096            # smaller tensors (biases, tiny layers) stay float16


def quantize_state_int8(state: dict) -> dict:
    """Symmetric per-output-row int8 of the floating tensors with >= 2 dims and at least
    INT8_MIN_NUMEL elements (w ~= q * scale, scale = max|row| / 127, float32); other
    floating tensors become float16. Inverse: :func:`dequantize_state`."""
    import torch

    out = {}
    for k, v in state.items():
        if not v.is_floating_point():
            out[k] = v
        elif v.dim() >= 2 and v.numel() >= INT8_MIN_NUMEL:
            w = v.detach().float().reshape(v.shape[0], -1)
            scale = (w.abs().amax(1) / 127.0).clamp_min(1e-12)
            out[k] = torch.round(w / scale[:, None]).clamp(-127, 127).to(torch.int8).reshape(v.shape)
            out[k + INT8_SUFFIX] = scale
        else:
            out[k] = v.half()
    return out


def dequantize_state(state: dict) -> dict:
    """Float32 tensors back from :func:`quantize_state_int8` (other tensors unchanged)."""
    out = {}
    for k, v in state.items():
        if k.endswith(INT8_SUFFIX):
            continue
        s = state.get(k + INT8_SUFFIX)
        out[k] = v if s is None else (v.float().reshape(v.shape[0], -1) * s[:, None]).reshape(v.shape)
    return out


def interpolate_states(start: dict, end: dict, alpha: float) -> dict:
    """(1 - alpha) * start + alpha * end for every floating-point tensor of two state dicts of
    one architecture (integer buffers, e.g. BatchNorm's step counters, from ``end``): the
    weight-space ensemble of a fine-tuned network with its initialisation (WiSE-FT, Wortsman
    et al., CVPR 2022). ValueError when the keys or shapes differ or alpha is outside [0, 1]."""
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    if start.keys() != end.keys():
        raise ValueError(f"the state dicts differ in keys: {sorted(set(start) ^ set(end))[:5]}")
    out = {}
    for k, b in end.items():
        a = start[k]
        if a.shape != b.shape:
            raise ValueError(f"{k}: shapes differ, {tuple(a.shape)} against {tuple(b.shape)}")
        out[k] = (a.float() * (1.0 - alpha) + b.float() * alpha).to(b.dtype) if b.is_floating_point() else b.clone()
    return out


def save_checkpoint(path: str | Path, model, optimizer=None, epoch: int = 0, config: Any = None,
                    arch: dict | None = None, extra: dict | None = None, half: bool = False,
                    quantize: str | None = None) -> Path:
    """Write a checkpoint atomically (temporary file + rename); returns the path.

    config: a dataclass or dict (stored as a dict). half=True stores floating weights as
    float16; quantize="int8" stores the large weight matrices as per-row int8 and the rest as
    float16 (both for shipped weights: loading casts them back to the model's dtype).
    """
    import dataclasses

    import torch

    if quantize not in (None, "int8"):
        raise ValueError(f"quantize must be None or 'int8', got {quantize!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = unwrap(model).state_dict()
    if quantize == "int8":
        state = quantize_state_int8(state)
    elif half:
        state = {k: (v.half() if v.is_floating_point() else v) for k, v in state.items()}
    if dataclasses.is_dataclass(config):
        config = dataclasses.asdict(config)
    payload = {
        "format": FORMAT, "version": VERSION, "arch": dict(arch or {}), "config": config,
        "epoch": int(epoch), "model": state,
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "extra": dict(extra or {}),
    }
    if quantize:
        payload["quantized"] = quantize
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path, map_location: str = "cpu") -> dict:
    """Read and validate the container (not the architecture) of a checkpoint file."""
    import pickle
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint file not found", path)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as exc:
        raise InputError(f"unreadable checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})",
                         path) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT or "model" not in ckpt:
        raise InputError("not a hybrid-vo checkpoint (missing format/model fields)", path)
    q = ckpt.get("quantized")
    if q == "int8":
        ckpt["model"] = dequantize_state(ckpt["model"])
    elif q is not None:
        raise InputError(f"checkpoint uses an unknown weight quantization {q!r}", path)
    return ckpt


def check_arch(path: str | Path, found: dict, expected: dict) -> None:
    """Raise InputError naming ``path`` and the differing keys when ``found != expected``."""
    if dict(found) == dict(expected):
        return
    keys = sorted(set(found) | set(expected))
    diffs = [f"{k}: file has {found.get(k, '<missing>')!r}, expected {expected.get(k, '<missing>')!r}"
             for k in keys if found.get(k) != expected.get(k)]
    raise InputError("checkpoint is for another architecture (" + "; ".join(diffs) + ")", path)


def load_checkpoint(path: str | Path, expected_arch: dict | None = None, model=None, optimizer=None,
                    map_location: str = "cpu", ckpt: dict | None = None) -> dict:
    """Load a checkpoint; check its architecture; optionally fill ``model``/``optimizer``.

    expected_arch: when given, the file's ``arch`` must equal it (else InputError).
    model: when given, its state is loaded strictly; a missing/unexpected key or a tensor of
    another size is an InputError naming the file (not a torch traceback).
    ckpt: what :func:`read_checkpoint` already returned for ``path`` (not read again).
    Returns the checkpoint dict (``epoch``, ``config``, ``arch``, ``extra``, ...).
    """
    if ckpt is None:
        ckpt = read_checkpoint(path, map_location)
    if expected_arch is not None:
        check_arch(path, ckpt.get("arch", {}), expected_arch)
    if model is not None:
        target = unwrap(model)
        own = target.state_dict()
        state = ckpt["model"]
        missing = sorted(set(own) - set(state))
        unexpected = sorted(set(state) - set(own))
        bad = [f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}" for k in own
               if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
        if missing or unexpected or bad:
            parts = []
            if missing:
                parts.append(f"missing {len(missing)} tensors (e.g. {missing[0]})")
            if unexpected:
                parts.append(f"{len(unexpected)} unexpected tensors (e.g. {unexpected[0]})")
            if bad:
                parts.append(f"{len(bad)} tensors of another size (e.g. {bad[0]})")
            raise InputError("checkpoint does not fit the model: " + "; ".join(parts), path)
        state = {k: v.to(own[k].dtype) if v.is_floating_point() else v for k, v in state.items()}
        target.load_state_dict(state, strict=True)
    if optimizer is not None and ckpt.get("optimizer") is not None:
        try:
            optimizer.load_state_dict(ckpt["optimizer"])
        except (ValueError, KeyError) as exc:
            raise InputError(f"optimizer state does not fit ({exc})", path) from None
    return ckpt


def load_network(path: str | Path, cls, name: str, what: str):
    """Build and load a network saved with ``arch["name"] == name`` -> (model, checkpoint).

    ``cls.from_arch(arch)`` rebuilds the architecture; InputError names the file when the
    checkpoint holds another kind of network ("not a {what} checkpoint") or an unknown variant.
    """
    ck = read_checkpoint(path)
    arch = ck.get("arch") or {}
    if arch.get("name") != name:
        raise InputError(f"not a {what} checkpoint (arch {arch.get('name')!r})", path)
    try:
        net = cls.from_arch(arch)
    except TypeError as exc:
        raise InputError(f"{what} checkpoint has an unknown architecture ({exc})", path) from None
    load_checkpoint(path, expected_arch=net.arch(), model=net, ckpt=ck)
    return net, ck


def latest_checkpoint(out_dir: str | Path, name: str = "last.pt") -> Path | None:
    """The resumable checkpoint in ``out_dir`` (``last.pt``), or None."""
    p = Path(out_dir) / name
    return p if p.is_file() else None
