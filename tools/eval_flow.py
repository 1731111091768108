#!/usr/bin/env python
"""Evaluate optical flow backends: OpenCV DIS presets and the learned network.

- End-point error (EPE, px) and KITTI outlier rate against the exact flow of synthetic test
  worlds not used in training (default seeds 2000/2001), at 320x96; also the EPE on the
  pixels that pass the forward-backward check and that check's coverage.
- Photometric warp error on real KITTI pairs (default 00 and 09 colour, held out from flow
  training): mean |img1 - img2(x + flow)| in grey levels (0-255) over pixels whose target lies
  inside the image, and over forward-backward-consistent pixels.

    .venv/bin/python tools/eval_flow.py [--weights W.pt] [--out DIR]

Writes DIR/eval_flow.json and DIR/eval_flow.png.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def synth_pairs(worlds, cache):
    from hybrid_vo.frontend.depth_train import open_synthetic

    out = []
    for w in worlds:
        seq, seed, n = (w.split(":") + ["20"])[:3]
        s = open_synthetic(seq, (320, 96), int(n), int(seed), cache)
        imgs = [s.image(i) for i in range(len(s))]
        for i in range(len(s) - 1):
            f = s.flow(i)
            if f is not None:
                out.append((imgs[i], imgs[i + 1], f))
    return out


def real_pairs(root, entries):
    from hybrid_vo.datasets.kitti import KittiOdometry

    out = []
    for e in entries:
        seq, cam = e.split("/")
        s = KittiOdometry(root, seq, camera=int(cam), size=(320, 96))
        imgs = [s.image(i) for i in range(len(s))]
        out += [(imgs[i], imgs[i + 1]) for i in range(len(s) - 1)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=None, help="learned flow checkpoint (default: shipped)")
    ap.add_argument("--synth", default="05:2000:60,07:2001:60")
    ap.add_argument("--synth-cache", default=str(REPO / "runs" / "synth_cache"))
    ap.add_argument("--root", default=None)
    ap.add_argument("--real", default="00/2,09/2")
    ap.add_argument("--fb-thresh", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(REPO / "runs" / "eval_flow"))
    a = ap.parse_args(argv)

    import torch

    torch.set_num_threads(a.threads)
    from hybrid_vo.eval.depth_metrics import flow_errors
    from hybrid_vo.frontend.depth_train import _shared_data
    from hybrid_vo.frontend.flow import DISFlow, LearnedFlow, forward_backward_mask, to_grey, warp_backward

    backends = {"dis_fast": DISFlow("fast"), "dis_medium": DISFlow("medium")}
    try:
        backends["learned"] = LearnedFlow(a.weights)
    except Exception as exc:  # InputError: weights missing -> DIS only, said clearly
        print(f"learned flow not evaluated: {exc}", file=sys.stderr)
    synth = synth_pairs(a.synth.split(","), a.synth_cache) if a.synth else []
    root = Path(a.root) if a.root else _shared_data() / "kitti"
    real = real_pairs(root, a.real.split(",")) if a.real and (root / "sequences").is_dir() else []
    res = {}
    for name, est in backends.items():
        r = {}
        epe, epe_fb, cov, outl, t = [], [], [], [], []
        for i1, i2, gt in synth:
            t0 = time.perf_counter()
            fw = est(i1, i2)
            t.append(time.perf_counter() - t0)
            m = forward_backward_mask(fw, est(i2, i1), a.fb_thresh)
            e = flow_errors(fw, gt)
            epe.append(e["epe"])
            outl.append(e["outliers"])
            ef = flow_errors(fw, gt, mask=m)
            if ef["n"]:
                epe_fb.append(ef["epe"])
            cov.append(float(m.mean()))
        if synth:
            r["synthetic"] = {"epe": float(np.mean(epe)), "outliers": float(np.mean(outl)),
                              "epe_fb_consistent": float(np.mean(epe_fb)) if epe_fb else None,
                              "fb_coverage": float(np.mean(cov)), "pairs": len(synth),
                              "seconds_per_pair": float(np.median(t))}
        ph, ph_fb, cov = [], [], []
        for i1, i2 in real:
            fw = est(i1, i2)
            m = forward_backward_mask(fw, est(i2, i1), a.fb_thresh)
            g1 = to_grey(i1).astype(np.float32)
            w2, inside = warp_backward(to_grey(i2).astype(np.float32), fw)
            err = np.abs(w2[..., 0] - g1)
            ph.append(float(err[inside].mean()))
            if m.any():
                ph_fb.append(float(err[m].mean()))
            cov.append(float(m.mean()))
        if real:
            r["real_kitti"] = {"photometric_l1": float(np.mean(ph)),
                               "photometric_l1_fb_consistent": float(np.mean(ph_fb)) if ph_fb else None,
                               "fb_coverage": float(np.mean(cov)), "pairs": len(real)}
        res[name] = r
    if real:
        zero = [float(np.abs(to_grey(i2).astype(np.float32) - to_grey(i1).astype(np.float32)).mean()) for i1, i2 in real]
        res["zero_flow"] = {"real_kitti": {"photometric_l1": float(np.mean(zero)), "pairs": len(real)}}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"synthetic_worlds": a.synth, "real": a.real, "fb_thresh": a.fb_thresh, "results": res}
    (out / "eval_flow.json").write_text(json.dumps(report, indent=2))
    print(f"{'backend':12s} {'EPE':>7s} {'outl%':>7s} {'EPE_fb':>7s} {'fbcov':>6s} {'photo':>7s} {'ph_fb':>7s} {'ms':>6s}")
    for name, r in res.items():
        s, k = r.get("synthetic", {}), r.get("real_kitti", {})
        f = lambda v, fmt="7.3f": (f"{v:{fmt}}" if isinstance(v, float) else f"{'-':>7s}")
        print(f"{name:12s} {f(s.get('epe'))} {f(100 * s['outliers'] if 'outliers' in s else None, '7.2f')} "
              f"{f(s.get('epe_fb_consistent'))} {f(s.get('fb_coverage'), '6.2f')} {f(k.get('photometric_l1'))} "
              f"{f(k.get('photometric_l1_fb_consistent'))} {f(1e3 * s['seconds_per_pair'] if 'seconds_per_pair' in s else None, '6.1f')}")
    _figure(backends, synth, out / "eval_flow.png")
    print(f"wrote {out / 'eval_flow.json'}")
    return 0


def _figure(backends, synth, path):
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

    i1, i2, gt = synth[len(synth) // 2]
    vmax = float(np.percentile(np.linalg.norm(gt, axis=2), 99)) + 1e-3
    panels = [("image 1", i1), ("exact flow", colour(gt, vmax))] + \
             [(n, colour(e(i1, i2), vmax)) for n, e in backends.items()]
    fig, ax = plt.subplots(len(panels), 1, figsize=(6, 1.9 * len(panels)))
    for a_, (t, im) in zip(ax, panels):
        a_.imshow(im)
        a_.set_title(t, fontsize=8)
        a_.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
