"""In-memory training samples for the depth network, built from :class:`Sequence` objects.

Three kinds, one per training mode (all images (3, H, W) float32 in [0, 1] at the working size):
- stereo:  left, right, f0b = f0 * baseline [px m]  (self-supervised stereo, Godard)
- synth:   image, q_gt (1, H, W) normalised inverse depth f / (f0 * depth), valid mask
- mono:    target, prev, next, K (3, 3), T_prev_tgt, T_next_tgt (4, 4)  (known poses)
A :class:`MixedDepthDataset` zips them so one batch holds a mini-batch of every active mode.
Augmentation (training only): random greyscale (replicated to 3 channels), brightness /
contrast / gamma jitter, horizontal flips (stereo: flip both and swap views, Godard's trick;
synth: flip image and depth; mono: no flip, it would change the poses).
"""
from __future__ import annotations

import numpy as np
import torch

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.frontend.stereo import sgbm_depth


def _to_chw(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32) / 255.0


def _is_grey(img: np.ndarray) -> bool:
    return bool(np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 1], img[..., 2]))


def stereo_samples(seq: Sequence, f0: float, step: int = 1, teacher: Sequence | None = None) -> list[dict]:
    """Stereo pairs of ``seq``; with ``teacher`` (the same frames at a higher resolution) each
    sample also carries SGBM's normalised inverse depth ``q_sgbm`` and ``sgbm_valid``."""
    import cv2

    rig = seq.stereo
    if rig is None:
        return []
    out = []
    w, h = seq.size
    for i in range(0, len(seq), step):
        r = seq.right_image(i)
        if r is None:
            continue
        s = {"left": _to_chw(seq.image(i)), "right": _to_chw(r), "f0b": np.float32(f0 * rig.baseline)}
        if teacher is not None:
            d_hi = sgbm_depth(teacher.image(i), teacher.right_image(i), teacher.intrinsics, rig.baseline)
            d = cv2.resize(d_hi, (w, h), interpolation=cv2.INTER_NEAREST)
            valid = d > 0
            q = np.zeros_like(d)
            q[valid] = seq.intrinsics.fx / (f0 * d[valid])
            s["q_sgbm"], s["sgbm_valid"] = q[None].astype(np.float32), valid[None]
        out.append(s)
    return out


def synth_samples(seq: Sequence, f0: float, step: int = 1, far_q: float | None = None) -> list[dict]:
    """Exact-depth samples of a synthetic world. Pixels without depth (sky, or beyond the
    256 m the export keeps) are masked out, or with ``far_q`` supervised as that normalised
    inverse depth (the network's far end), so the network learns that sky is far: a sky
    predicted near, with its near-zero flow, reads as "no translation" to PnP."""
    out = []
    f = seq.intrinsics.fx
    for i in range(0, len(seq), step):
        d = seq.depth(i)
        if d is None:
            continue
        valid = np.isfinite(d) & (d > 0)
        q = np.zeros_like(d, dtype=np.float32)
        q[valid] = f / (f0 * d[valid])
        if far_q is not None:
            q[~valid] = far_q
            valid = np.ones_like(valid)
        out.append({"image": _to_chw(seq.image(i)), "q_gt": q[None], "valid": valid[None]})
    return out


def mono_samples(seq: Sequence, step: int = 1) -> list[dict]:
    poses = seq.poses
    if poses is None or len(seq) < 3:
        return []
    imgs = [_to_chw(seq.image(i)) for i in range(len(seq))]
    K = seq.intrinsics.K.astype(np.float32)
    out = []
    for i in range(1, len(seq) - 1, step):
        Ti = poses[i]
        out.append({"target": imgs[i], "prev": imgs[i - 1], "next": imgs[i + 1], "K": K,
                    "T_prev_tgt": (np.linalg.inv(poses[i - 1]) @ Ti).astype(np.float32),
                    "T_next_tgt": (np.linalg.inv(poses[i + 1]) @ Ti).astype(np.float32)})
    return out


class Augment:
    """Photometric jitter and greyscale conversion, applied identically to a group of images."""

    def __init__(self, grey_prob: float = 0.5, jitter: float = 0.2, rng: np.random.Generator | None = None):
        self.grey_prob, self.jitter = grey_prob, jitter
        self.rng = rng

    def _r(self):
        return self.rng if self.rng is not None else np.random

    def __call__(self, imgs: list[np.ndarray]) -> list[np.ndarray]:
        r = self._r()
        grey = r.random() < self.grey_prob
        b = 1.0 + r.uniform(-self.jitter, self.jitter)
        c = 1.0 + r.uniform(-self.jitter, self.jitter)
        g = 1.0 + r.uniform(-self.jitter, self.jitter)
        out = []
        for x in imgs:
            if grey:
                y = 0.299 * x[0] + 0.587 * x[1] + 0.114 * x[2]
                x = np.repeat(y[None], 3, axis=0)
            m = x.mean()
            x = np.clip((x - m) * c + m * b, 0.0, 1.0) ** g
            out.append(x.astype(np.float32))
        return out


class ModeDataset(torch.utils.data.Dataset):
    """Samples of one mode with training-time augmentation."""

    def __init__(self, kind: str, samples: list[dict], augment: bool = True, grey_prob: float = 0.5,
                 flip_prob: float = 0.5, crop_width: int = 0):
        self.kind, self.samples = kind, samples
        self.augment, self.flip_prob = augment, flip_prob
        self.crop_width = int(crop_width)
        self.aug = Augment(grey_prob)

    def _crop(self, s: dict) -> dict:
        """Random full-height crop of ``crop_width`` columns (multiple of 32) of every image-
        shaped array; the principal point of mono samples moves with it."""
        w = next(v for v in s.values() if isinstance(v, np.ndarray) and v.ndim == 3).shape[-1]
        cw = self.crop_width
        if cw <= 0 or cw >= w:
            return s
        x0 = int(np.random.randint(0, w - cw + 1))
        out = {}
        for k, v in s.items():
            if isinstance(v, np.ndarray) and v.ndim == 3 and v.shape[-1] == w:
                out[k] = np.ascontiguousarray(v[..., x0:x0 + cw])
            else:
                out[k] = v
        if "K" in out:
            K = out["K"].copy()
            K[0, 2] -= x0
            out["K"] = K
        return out

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        s = dict(self.samples[i])
        if not self.augment:
            return {k: torch.as_tensor(np.asarray(v)) for k, v in s.items()}
        s = self._crop(s)
        if self.kind == "stereo":
            left, right = self.aug([s["left"], s["right"]])
            # Godard's flip: mirrored right image becomes the left one; the SGBM teacher is
            # for the original left view only, so it is masked out on flipped samples
            if np.random.random() < self.flip_prob:
                left, right = right[..., ::-1].copy(), left[..., ::-1].copy()
                if "sgbm_valid" in s:
                    s["sgbm_valid"] = np.zeros_like(s["sgbm_valid"])
            s["left"], s["right"] = left, right
        elif self.kind == "synth":
            (img,) = self.aug([s["image"]])
            q, v = s["q_gt"], s["valid"]
            if np.random.random() < self.flip_prob:
                img, q, v = img[..., ::-1].copy(), q[..., ::-1].copy(), v[..., ::-1].copy()
            s["image"], s["q_gt"], s["valid"] = img, q, v
        elif self.kind == "mono":
            s["target"], s["prev"], s["next"] = self.aug([s["target"], s["prev"], s["next"]])
        return {k: torch.as_tensor(np.asarray(v)) for k, v in s.items()}


class MixedDepthDataset(torch.utils.data.Dataset):
    """Zips mode datasets: item i holds item i mod len(mode) of every mode (one epoch = the
    longest mode once)."""

    def __init__(self, modes: dict[str, ModeDataset]):
        self.modes = {k: v for k, v in modes.items() if len(v) > 0}
        if not self.modes:
            from hybrid_vo.errors import InputError

            raise InputError("depth training: no training samples (check the data roots and modes)")

    def __len__(self) -> int:
        return max(len(v) for v in self.modes.values())

    def __getitem__(self, i: int) -> dict:
        return {k: v[i % len(v)] for k, v in self.modes.items()}
