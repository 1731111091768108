"""Dense optical flow between consecutive frames: OpenCV DIS (default) and a learned network.

Every estimator is a :class:`FlowEstimator`: ``flow = est(img1, img2)`` takes two RGB uint8
images (H, W, 3) of the same size and returns (H, W, 2) float32 flow (u, v) in pixels from
frame k (img1) to frame k+1 (img2), stored per pixel of img1 (docs/conventions.md).

:func:`forward_backward_mask` marks pixels whose forward flow is undone by the backward flow
(occlusions, out-of-view motion and mismatches fail the check).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError


def _check_pair(img1: np.ndarray, img2: np.ndarray) -> None:
    for name, im in (("img1", img1), ("img2", img2)):
        if not isinstance(im, np.ndarray) or im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] not in (1, 3)):
            raise InputError(f"flow: {name} must be an (H, W, 3) or (H, W) image, got "
                             f"{getattr(im, 'shape', type(im))}")
    if img1.shape[:2] != img2.shape[:2]:
        raise InputError(f"flow: images differ in size: {img1.shape[:2]} vs {img2.shape[:2]}")


def to_grey(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB or (H, W) -> (H, W) uint8 grey (ITU-R 601 luma, as cv2)."""
    import cv2

    im = np.asarray(img)
    if im.dtype != np.uint8:
        im = np.clip(im, 0, 255).astype(np.uint8)
    if im.ndim == 2:
        return im
    if im.shape[2] == 1:
        return im[..., 0]
    return cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)


class FlowEstimator:
    """Interface: ``__call__(img1, img2) -> (H, W, 2) float32`` flow from img1 to img2."""

    name = "base"

    def __call__(self, img1: np.ndarray, img2: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def forward_backward(self, img1: np.ndarray, img2: np.ndarray, thresh: float = 1.0
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward flow, backward flow and the forward-backward consistency mask of img1."""
        fw = self(img1, img2)
        bw = self(img2, img1)
        return fw, bw, forward_backward_mask(fw, bw, thresh)


_DIS_PRESETS = {"ultrafast": 0, "fast": 1, "medium": 2}


class DISFlow(FlowEstimator):
    """OpenCV Dense Inverse Search (Kroeger et al. 2016) on grey images.

    preset "fast" (default) runs well above 100 frames/s at 320x96 on one core
    (``hybrid-vo bench frontend``); "medium" is slower and more accurate, "ultrafast" faster.
    """

    name = "dis"

    def __init__(self, preset: str = "fast"):
        import cv2

        if preset not in _DIS_PRESETS:
            raise InputError(f"DIS preset must be one of {sorted(_DIS_PRESETS)}, got {preset!r}")
        self.preset = preset
        self._dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[preset])
        self._dis.setUseSpatialPropagation(True)

    def __call__(self, img1: np.ndarray, img2: np.ndarray) -> np.ndarray:
        _check_pair(img1, img2)
        flow = self._dis.calc(to_grey(img1), to_grey(img2), None)
        return np.ascontiguousarray(flow, dtype=np.float32)


def warp_backward(field: np.ndarray, flow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``field`` (H, W, C) at x + flow(x) bilinearly.

    Returns (sampled (H, W, C) float32, inside (H, W) bool: target lies inside the image).
    """
    import cv2

    h, w = flow.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx = u + flow[..., 0]
    my = v + flow[..., 1]
    sampled = cv2.remap(np.asarray(field, dtype=np.float32), mx, my, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
    if sampled.ndim == 2:
        sampled = sampled[..., None]
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    return sampled, inside


def compose_flows(flow_01: np.ndarray, flow_12: np.ndarray) -> np.ndarray:
    """Flow 0 -> 2 (H, W, 2) from flow 0 -> 1 and flow 1 -> 2: f02(x) = f01(x) + f12(x + f01(x)),
    f12 sampled bilinearly; NaN where x + f01(x) leaves frame 1. Exact for points seen in all
    three frames (a point hidden in frame 1 takes its occluder's motion there)."""
    f12, inside = warp_backward(flow_12, flow_01)
    out = np.asarray(flow_01, np.float32) + f12
    out[~inside] = np.nan
    return out


def skip_flow(flows: list, i: int, stride: int) -> np.ndarray | None:
    """Flow i -> i + stride (H, W, 2) from the consecutive flows ``flows[k]``: k -> k+1, composed
    (:func:`compose_flows`); None when one of them is missing."""
    steps = flows[i:i + stride]
    if len(steps) < stride or any(f is None for f in steps):
        return None
    out = steps[0]
    for f in steps[1:]:
        out = compose_flows(out, f)
    return out


def forward_backward_mask(flow_fw: np.ndarray, flow_bw: np.ndarray, thresh: float = 1.0,
                          rel: float = 0.05) -> np.ndarray:
    """Forward-backward consistency of flow (H, W, 2) img1->img2 with flow_bw img2->img1.

    A pixel x of img1 is kept when x + fw(x) lands inside img2 and
    |fw(x) + bw(x + fw(x))| < thresh + rel * (|fw(x)| + |bw(x + fw(x))|)  (pixels),
    the test of Sundaram et al. 2010 with an absolute floor. Returns (H, W) bool.
    """
    fw = np.asarray(flow_fw, dtype=np.float32)
    bw = np.asarray(flow_bw, dtype=np.float32)
    if fw.shape != bw.shape or fw.ndim != 3 or fw.shape[2] != 2:
        raise InputError(f"forward_backward_mask: flows must both be (H, W, 2), got {fw.shape} and {bw.shape}")
    if thresh <= 0:
        raise InputError(f"forward_backward_mask: thresh must be > 0, got {thresh}")
    bw_at, inside = warp_backward(bw, fw)
    err = np.linalg.norm(fw + bw_at, axis=-1)
    mag = np.linalg.norm(fw, axis=-1) + np.linalg.norm(bw_at, axis=-1)
    return inside & (err < thresh + rel * mag)


SELF_TEST_SHIFT_PX = 3.0


def shift_response(est: FlowEstimator, shift_px: float = SELF_TEST_SHIFT_PX) -> float:
    """Median u-flow ``est`` reads between a fixed smooth random texture (96 x 320) and the
    same texture shifted right by ``shift_px`` pixels: a motion sanity check of an estimator
    (DIS reads about the shift)."""
    import cv2

    img = (np.random.default_rng(0).random((96, 320, 3)) * 255).astype(np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    M = np.float32([[1, 0, shift_px], [0, 1, 0]])
    img2 = cv2.warpAffine(img, M, (320, 96), borderMode=cv2.BORDER_REFLECT)
    return float(np.median(est(img, img2)[..., 0]))


class LearnedFlow(FlowEstimator):
    """The compact learned flow network (hybrid_vo.frontend.flow_net), on CPU by default.

    path None loads the shipped weights hybrid_vo/weights/flow_*.pt. On loading, the network
    reads a 3 px shift of a texture (:func:`shift_response`); weights that read less than half
    of it do not track motion, which is said on stderr (the shipped weights read 0.01 px: see
    their model card).
    """

    name = "learned"

    def __init__(self, path: str | Path | None = None, device: str = "cpu"):
        import logging

        from hybrid_vo.frontend.flow_net import load_flow_net

        self.device = device
        self.net, self.meta = load_flow_net(path, device=device)
        self.shift_read_px = shift_response(self)
        if not abs(self.shift_read_px - SELF_TEST_SHIFT_PX) < 0.5 * SELF_TEST_SHIFT_PX:
            logging.getLogger(__name__).warning(
                f"hybrid-vo: the learned flow weights ({path or 'shipped'}) read a {SELF_TEST_SHIFT_PX:g} px "
                f"shift as {self.shift_read_px:.2f} px: they do not track motion; use flow.name: dis "
                "or train the network longer (hybrid-vo train flow --recipe flow_synth_320x96)")

    def __call__(self, img1: np.ndarray, img2: np.ndarray) -> np.ndarray:
        from hybrid_vo.frontend.flow_net import predict_flow

        _check_pair(img1, img2)
        return predict_flow(self.net, img1, img2, device=self.device)


def make_flow_estimator(name: str = "dis", **kwargs) -> FlowEstimator:
    """'dis' (OpenCV DIS, the default) or 'learned' (shipped network)."""
    key = (name or "dis").lower()
    if key == "dis":
        return DISFlow(**kwargs)
    if key == "learned":
        return LearnedFlow(**kwargs)
    raise InputError(f"unknown flow estimator {name!r}; choose 'dis' or 'learned'")


def flow_estimator_from_config(cfg) -> FlowEstimator:
    """The flow estimator of a :class:`~hybrid_vo.odometry.config.FlowConfig`: DIS at its
    preset, or the learned network from its weights ("" = the shipped ones)."""
    kwargs = {"preset": cfg.preset} if cfg.name == "dis" else {"path": cfg.weights or None}
    return make_flow_estimator(cfg.name, **kwargs)
