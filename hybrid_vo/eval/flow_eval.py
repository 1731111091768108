"""Evaluation of optical flow backends: OpenCV DIS presets and the learned network
(``hybrid-vo eval flow``).

- Synthetic test worlds (SEQ:SEED:FRAMES, not used in training) at 320x96: end-point error
  (EPE, px) and KITTI outlier rate against the exact flow; the EPE on the pixels that pass
  the forward-backward check and that check's coverage; median seconds per pair.
- Real KITTI pairs ("SEQ/CAMERA", 320x96): the photometric warp error mean |img1 -
  img2(x + flow)| in grey levels (0-255) over pixels whose target lies inside the image and
  over forward-backward-consistent pixels; zero flow as the floor to beat.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.errors import InputError
from hybrid_vo.eval.depth_eval import open_world
from hybrid_vo.eval.depth_metrics import flow_errors
from hybrid_vo.frontend.flow import (DISFlow, LearnedFlow, forward_backward_mask, skip_flow, to_grey,
                                     warp_backward)
from hybrid_vo.io.atomic import write_figure_atomic, write_json_atomic

SIZE = (320, 96)


def synth_pairs(worlds, cache=None, stride: int = 1, moving_cars: int = 0) -> list[tuple]:
    """(img1, img2, exact flow (H, W, 2), moving mask (H, W) or None) of every pair k -> k + stride
    of the synthetic worlds [(seq, seed, frames)]; beyond stride 1 the exact flow is the
    composition of the consecutive ones (:func:`~hybrid_vo.frontend.flow.compose_flows`);
    moving_cars: per 1000 frames (worlds of their own)."""
    out = []
    for seq, seed, n in worlds:
        s = open_world(seq, seed, n, cache, SIZE, moving_cars)
        imgs = [s.image(i) for i in range(len(s))]
        flows = [s.flow(i) for i in range(len(s) - 1)]
        for i in range(len(s) - stride):
            gt = skip_flow(flows, i, stride)
            if gt is not None:
                out.append((imgs[i], imgs[i + stride], gt, s.moving_mask(i)))
    return out


def parse_real(text: str | None) -> list[tuple[str, int]]:
    """'00/2,09/2' -> [('00', 2), ('09', 2)] (KITTI odometry sequence / camera)."""
    out = []
    for e in [e.strip() for e in (text or "").split(",") if e.strip()]:
        seq, _, cam = e.partition("/")
        if not (seq.isdigit() and cam.isdigit()):
            raise InputError(f"--real: {e!r} must look like SEQ/CAMERA, e.g. 00/2")
        out.append((f"{int(seq):02d}", int(cam)))
    return out


def real_pairs(root: Path, entries) -> list[tuple]:
    """(img1, img2) of every consecutive pair of the KITTI clips [(seq, camera)] at 320x96."""
    out = []
    for seq, cam in entries:
        s = KittiOdometry(root, seq, camera=cam, size=SIZE)
        imgs = [s.image(i) for i in range(len(s))]
        out += [(imgs[i], imgs[i + 1]) for i in range(len(s) - 1)]
    return out


BANDS_PX = (0.0, 2.0, 8.0, 32.0, np.inf)   # bands of the true displacement |flow| (px)


def _band_name(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g} px" if np.isfinite(hi) else f">={lo:g} px"


def score_synthetic(est, synth, fb_thresh: float = 1.0) -> dict:
    """EPE, outliers, the forward-backward-consistent EPE and coverage, seconds per pair, the EPE
    by band of true displacement and on moving-object pixels, of ``est(img1, img2)`` on the
    :func:`synth_pairs`; pixels pooled over the pairs for the bands and the moving objects."""
    epe, epe_fb, cov, outl, t = [], [], [], [], []
    band_sum, band_n = np.zeros(len(BANDS_PX) - 1), np.zeros(len(BANDS_PX) - 1)
    mov_sum, mov_n = 0.0, 0
    for i1, i2, gt, moving in synth:
        t0 = time.perf_counter()
        fw = est(i1, i2)
        t.append(time.perf_counter() - t0)
        m = forward_backward_mask(fw, est(i2, i1), fb_thresh)
        e = flow_errors(fw, gt)
        epe.append(e["epe"])
        outl.append(e["outliers"])
        ef = flow_errors(fw, gt, mask=m)
        if ef["n"]:
            epe_fb.append(ef["epe"])
        cov.append(float(m.mean()))
        err = np.linalg.norm(fw - gt, axis=2)
        ok = np.isfinite(err)
        mag = np.linalg.norm(gt, axis=2)
        band = np.digitize(mag, BANDS_PX[1:-1])
        band_sum += np.bincount(band[ok], err[ok], len(band_sum))
        band_n += np.bincount(band[ok], minlength=len(band_n))
        if moving is not None:
            mov_sum, mov_n = mov_sum + float(err[ok & moving].sum()), mov_n + int((ok & moving).sum())
    return {"epe": float(np.mean(epe)), "outliers": float(np.mean(outl)),
            "epe_fb_consistent": float(np.mean(epe_fb)) if epe_fb else None,
            "fb_coverage": float(np.mean(cov)), "pairs": len(synth), "seconds_per_pair": float(np.median(t)),
            "epe_by_displacement": {_band_name(lo, hi): (float(band_sum[b] / band_n[b]) if band_n[b] else None)
                                    for b, (lo, hi) in enumerate(zip(BANDS_PX[:-1], BANDS_PX[1:]))},
            "pixels_by_displacement": [int(x) for x in band_n],
            "epe_moving": float(mov_sum / mov_n) if mov_n else None, "pixels_moving": mov_n}


def score_real(est, real, fb_thresh: float = 1.0) -> dict:
    """The photometric warp error of ``est(img1, img2)`` on real pairs (grey levels), over the
    pixels whose target is inside the image and over the forward-backward-consistent ones."""
    ph, ph_fb, cov = [], [], []
    for i1, i2 in real:
        fw = est(i1, i2)
        m = forward_backward_mask(fw, est(i2, i1), fb_thresh)
        g1 = to_grey(i1).astype(np.float32)
        w2, inside = warp_backward(to_grey(i2).astype(np.float32), fw)
        err = np.abs(w2[..., 0] - g1)
        ph.append(float(err[inside].mean()))
        if m.any():
            ph_fb.append(float(err[m].mean()))
        cov.append(float(m.mean()))
    return {"photometric_l1": float(np.mean(ph)),
            "photometric_l1_fb_consistent": float(np.mean(ph_fb)) if ph_fb else None,
            "fb_coverage": float(np.mean(cov)), "pairs": len(real)}


def score_backend(est, synth, real, fb_thresh: float = 1.0, strided: dict | None = None) -> dict:
    """{"synthetic": ..., "synthetic_stride_S": ... for each of ``strided`` {S: pairs},
    "real_kitti": ...} of one flow estimator ``est(img1, img2)``."""
    r = {}
    if synth:
        r["synthetic"] = score_synthetic(est, synth, fb_thresh)
    for stride, pairs in (strided or {}).items():
        if pairs:
            r[f"synthetic_stride_{stride}"] = score_synthetic(est, pairs, fb_thresh)
    if real:
        r["real_kitti"] = score_real(est, real, fb_thresh)
    return r


BACKENDS = ("dis_fast", "dis_medium", "learned")


def check_backends(names, weights=None) -> None:
    """InputError for an unknown backend name or missing learned-flow weights (before any
    network is loaded or data read)."""
    for n in names:
        if n not in BACKENDS:
            raise InputError(f"--backends: unknown backend {n!r}; choose from {', '.join(BACKENDS)}")
    if "learned" in names and weights is not None and not Path(weights).is_file():
        raise InputError("flow weights not found", weights)


def make_backends(names, weights=None, log=None) -> dict:
    """{name: estimator} for 'dis_fast', 'dis_medium', 'learned' (the learned one is left out,
    said through ``log``, when its weights cannot be loaded)."""
    check_backends(names, weights)
    out = {}
    for n in names:
        if n in ("dis_fast", "dis_medium"):
            out[n] = DISFlow(n.split("_", 1)[1])
        elif n == "learned":
            try:
                out[n] = LearnedFlow(weights)
            except InputError as exc:
                if log is not None:
                    log(f"learned flow not evaluated: {exc}")
    return out


def run_flow_eval(out: Path, weights=None, worlds=(), cache=None, root: Path | None = None,
                  real=(), fb_thresh: float = 1.0, backends=("dis_fast", "dis_medium", "learned"),
                  figure: bool = True, log=None, strides=(), moving_cars: int = 0) -> dict:
    """Score each backend on the synthetic ``worlds`` (consecutive pairs, and pairs k -> k + s
    for each of ``strides`` beyond 1: the frame skips, larger displacements) and the real KITTI
    clips ``real`` under ``root`` (when present). Writes OUT/eval_flow.json (and
    OUT/eval_flow.png); returns the report. moving_cars: per 1000 frames of the synthetic worlds."""
    check_backends(backends, weights)
    if any(int(s) < 2 for s in strides):
        raise InputError(f"--strides: frame skips are 2 or more, got {list(strides)}")
    if moving_cars < 0:
        raise InputError(f"--moving-cars must be >= 0, got {moving_cars}")
    synth = synth_pairs(worlds, cache, 1, moving_cars) if worlds else []
    strided = {int(s): synth_pairs(worlds, cache, int(s), moving_cars) for s in strides} if worlds else {}
    pairs = []
    if real and root is not None and (Path(root) / "sequences").is_dir():
        pairs = real_pairs(Path(root), real)
    elif real and log is not None:
        log(f"no KITTI odometry root{' at ' + str(root) if root else ''}: no real-data rows")
    if not synth and not pairs:
        raise InputError("nothing to evaluate: no --synth world and no real KITTI pair")
    est = make_backends(backends, weights, log)  # the networks load once there is data
    res = {name: score_backend(e, synth, pairs, fb_thresh, strided) for name, e in est.items()}
    if pairs:
        zero = [float(np.abs(to_grey_f(i2) - to_grey_f(i1)).mean()) for i1, i2 in pairs]
        res["zero_flow"] = {"real_kitti": {"photometric_l1": float(np.mean(zero)), "pairs": len(pairs)}}
    report = {"synthetic_worlds": [f"{s}:{seed}:{n}" for s, seed, n in worlds], "strides": sorted(strided),
              "moving_cars_per_1000_frames": moving_cars,
              "real": [f"{s}/{c}" for s, c in real], "fb_thresh": fb_thresh,
              "weights": str(weights or "shipped"), "results": res}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "eval_flow.json", report)
    if figure:
        _figure(est, synth, out / "eval_flow.png")
    return report


def to_grey_f(img: np.ndarray) -> np.ndarray:
    """Grey image as float32 grey levels 0-255."""
    return to_grey(img).astype(np.float32)


def format_flow_report(report: dict) -> str:
    """The text table of a :func:`run_flow_eval` report (one row per backend)."""
    lines = [f"{'backend':12s} {'EPE':>7s} {'outl%':>7s} {'EPE_fb':>7s} {'fbcov':>6s} {'photo':>7s} {'ph_fb':>7s} {'ms':>6s}"]
    for name, r in report["results"].items():
        s, k = r.get("synthetic", {}), r.get("real_kitti", {})
        f = lambda v, fmt="7.3f": (f"{v:{fmt}}" if isinstance(v, float) else f"{'-':>7s}")  # noqa: E731
        lines.append(
            f"{name:12s} {f(s.get('epe'))} {f(100 * s['outliers'] if 'outliers' in s else None, '7.2f')} "
            f"{f(s.get('epe_fb_consistent'))} {f(s.get('fb_coverage'), '6.2f')} {f(k.get('photometric_l1'))} "
            f"{f(k.get('photometric_l1_fb_consistent'))} "
            f"{f(1e3 * s['seconds_per_pair'] if 'seconds_per_pair' in s else None, '6.1f')}")
    return "\n".join(lines + _hard_cases(report))


def _hard_cases(report: dict) -> list[str]:
    """Lines of the synthetic EPE by frame skip, by true displacement and on moving objects."""
    bands = [_band_name(lo, hi) for lo, hi in zip(BANDS_PX[:-1], BANDS_PX[1:])]
    lines = ["", f"{'backend':12s} {'pairs':>12s} {'EPE':>7s} {'outl%':>7s} "
             + " ".join(f"{b:>10s}" for b in bands) + f" {'moving':>7s}"]
    for name, r in report["results"].items():
        for key in sorted(k for k in r if k.startswith("synthetic")):
            s = r[key]
            f = lambda v, w=7: f"{v:{w}.3f}" if isinstance(v, float) else f"{'-':>{w}s}"  # noqa: E731
            label = "k -> k+1" if key == "synthetic" else f"k -> k+{key.rsplit('_', 1)[1]}"
            lines.append(f"{name:12s} {label:>12s} {f(s['epe'])} {f(100 * s['outliers'])} "
                         + " ".join(f(s["epe_by_displacement"][b], 10) for b in bands)
                         + f" {f(s['epe_moving'])}")
    return lines if len(lines) > 2 else []


def _figure(backends, synth, path: Path) -> None:
    """Image, exact flow and each backend's flow (HSV colour wheel) of the middle pair."""
    if not synth:
        return
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def colour(f, vmax):
        mag, ang = cv2.cartToPolar(f[..., 0].astype(np.float32), f[..., 1].astype(np.float32))
        hsv = np.zeros(f.shape[:2] + (3,), np.uint8)
        hsv[..., 0] = (ang * 90 / np.pi).astype(np.uint8)
        hsv[..., 1] = 255
        hsv[..., 2] = np.clip(mag / vmax * 255, 0, 255).astype(np.uint8)
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)

    i1, i2, gt, _ = synth[len(synth) // 2]
    vmax = float(np.percentile(np.linalg.norm(gt, axis=2), 99)) + 1e-3
    panels = [("image 1", i1), ("exact flow", colour(gt, vmax))] + \
             [(n, colour(e(i1, i2), vmax)) for n, e in backends.items()]
    fig, ax = plt.subplots(len(panels), 1, figsize=(6, 1.9 * len(panels)))
    for a_, (t, im) in zip(ax, panels):
        a_.imshow(im)
        a_.set_title(t, fontsize=8)
        a_.axis("off")
    fig.tight_layout()
    write_figure_atomic(fig, path, dpi=90)
    plt.close(fig)
