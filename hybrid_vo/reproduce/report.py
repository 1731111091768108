"""The reproduce run's reports: the time estimate from a short timing run, and Table I."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.entries import open_entry
from hybrid_vo.frontend.flow import make_flow_estimator
from hybrid_vo.lvo.train_config import arch_from_config
from hybrid_vo.reproduce.recipes import depth_config, lvo_config

# Table I of Zhao et al. 2018 (real KITTI): (t_rel %, r_rel deg/100 m); VISO2-M: the mean only
PAPER_LVO = {
    "2d": {"03": (3.35, 1.62), "04": (4.15, 2.53), "05": (2.49, 1.19), "06": (3.19, 1.54),
           "07": (17.2, 10.4), "10": (7.24, 3.06), "mean": (6.27, 3.39)},
    "3d": {"03": (3.18, 1.31), "04": (2.04, 0.81), "05": (2.59, 0.99), "06": (1.39, 0.95),
           "07": (2.81, 2.54), "10": (4.38, 3.12), "mean": (2.73, 1.62)},
}
PAPER_VISO2M_MEAN = (19.00, 3.23)


def _time(fn, reps: int = 2) -> float:
    """Seconds per call of ``fn`` (one warm-up call, then the median of ``reps``)."""
    fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def _steps(n_items: int, batch: int, epochs: int, max_steps: int) -> int:
    per_epoch = max(1, n_items // max(1, min(batch, n_items))) if n_items else 0
    s = per_epoch * epochs
    return min(s, max_steps) if max_steps else s


def _frames_of(entries) -> int:
    n = 0
    for e in entries:
        a, b = e.split("/")[2].split(":")
        n += int(b) - int(a)
    return n


def estimate_stages(opt, budget, plan: dict, device: str) -> dict:
    """Seconds per stage predicted from a short timing run: two training steps of each network
    at its batch size and working size (random inputs), the front end (DIS flow, depth
    inference) on one real frame, times the planned steps and frames; a stage with a time
    limit is capped by it."""
    import torch

    W, H = opt.size
    root = Path(opt.root)
    est: dict[str, float] = {}
    threads = torch.get_num_threads()
    try:
        return _estimate(opt, budget, plan, device, W, H, root, est)
    finally:
        torch.set_num_threads(threads)


def _estimate(opt, budget, plan, device, W, H, root, est):
    import torch

    torch.set_num_threads(1)     # as the pipeline runs the networks (RunConfig.torch_threads)
    per_frame = _front_end_s(plan, root, W, H)
    est["depth"] = _depth_stage_s(opt, budget, plan, device, W, H)
    est["flow"] = 0.0 if opt.flow == "dis" else est["depth"]
    est["lvo"] = _lvo_stage_s(opt, budget, plan, device, per_frame)
    # calibration and test: the pipeline per frame (front end with the backward flow and a
    # stride-2 pair, L-VO, PnP ~ 2 x the front end; the baseline about a third more)
    pipe = 2.0 * per_frame + 0.02
    est["calibrate"] = sum(c["frames"][1] - c["frames"][0] for c in plan["calib"] if c["poses"]) * pipe
    est["test"] = sum(t["frames"][1] - t["frames"][0] for t in plan["test"]) * pipe * 1.35
    est["per_frame_front_end_s"] = per_frame
    return {k: float(v) for k, v in est.items()}


def _front_end_s(plan, root, W, H) -> float:
    """Seconds of the front end per frame (flow + depth inference) on a real frame of the first
    training clip (0.05 without one)."""
    first = plan["flow_fit"][0] if plan["flow_fit"] else None
    if not first:
        return 0.05
    from hybrid_vo.frontend.depth import load_depth_predictor

    s = open_entry(root, first, (W, H))
    if len(s) < 2:
        return 0.05
    im0, im1 = s.image(0), s.image(1)
    flow = make_flow_estimator("dis")
    dp = load_depth_predictor()
    return _time(lambda: flow(im0, im1)) + _time(lambda: dp.predict(im0, s.intrinsics))


def _depth_stage_s(opt, budget, plan, device, W, H) -> float:
    """Seconds of the depth stage: its steps times one timed training step (more with the
    stereo losses), plus loading (and the SGBM teacher), capped by its time limit."""
    n_depth = _frames_of(plan["depth_fit"])
    if not n_depth:
        return 0.0
    import dataclasses

    import torch

    from hybrid_vo.frontend.depth_net import DepthNet

    cfg = depth_config(opt, budget, plan, "cpu")
    net = DepthNet(**dataclasses.asdict(cfg.net)).to(device)
    x = torch.rand(max(1, min(cfg.batch_size, n_depth)), 3, H, W, device=device)

    def depth_step():
        sum(o.mean() for o in net(x)).backward()

    torch.set_num_threads(max(1, cfg.threads))   # as training runs
    step = _time(depth_step)
    steps = _steps(n_depth, cfg.batch_size, cfg.epochs, cfg.max_steps)
    t = steps * step * (2.5 if cfg.w_stereo > 0 else 1.0)   # stereo losses: ~1.5 x the net
    t += n_depth * 0.05 * (4 if cfg.w_sgbm > 0 else 1)         # loading (+ SGBM teacher)
    return min(t, 60 * cfg.time_limit_min) if cfg.time_limit_min else t


def _lvo_stage_s(opt, budget, plan, device, per_frame: float) -> float:
    """Seconds of the L-VO stage: caching the pairs with the pipeline's front end, then its steps
    times one timed training step, capped by its time limit."""
    if not plan["lvo_fit"]:
        return 0.0
    import torch

    from hybrid_vo.lvo.network import LVONet

    n_lvo = _frames_of(plan["lvo_fit"]) + sum(c["frames"][1] - c["frames"][0] for c in plan["calib"])
    cfg = lvo_config(opt, budget, plan, "cpu", "", Path("."))
    net = LVONet(arch_from_config(cfg)).to(device)
    aw, ah = net.arch.input_size
    n_pairs = max(1, _frames_of(plan["lvo_fit"]) - len(plan["lvo_fit"]))
    b = max(1, min(cfg.batch_size, n_pairs))
    f_in = torch.rand(b, 2, ah, aw, device=device)
    d_in = torch.rand(b, 2, ah, aw, device=device)

    def lvo_step():
        tr, rot = net(f_in, d_in)
        (tr.square().mean() + rot.square().mean()).backward()

    torch.set_num_threads(max(1, cfg.threads))
    t = _steps(n_pairs, cfg.batch_size, cfg.epochs, cfg.max_steps) * _time(lvo_step)
    if cfg.time_limit_min:
        t = min(t, 60 * cfg.time_limit_min)
    return n_lvo * per_frame + t


def format_estimate(est: dict) -> str:
    lines = ["reproduce: estimated time per stage (from a short timing run):"]
    tot = 0.0
    for k in ("depth", "flow", "lvo", "calibrate", "test"):
        v = est.get(k, 0.0)
        tot += v
        lines.append(f"  {k:<10}{_hms(v):>12}")
    lines.append(f"  {'total':<10}{_hms(tot):>12}")
    return "\n".join(lines)


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{(s % 3600) // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def table1(summary: dict) -> str:
    """Table I's layout (t_rel % / r_rel deg/100 m per test sequence and the mean) with the
    paper's figures beside ours; clips shorter than 100 m have no t_rel, so a second table
    gives their per-frame errors."""
    f = lambda v, p=2: "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{p}f}"  # noqa: E731
    tests = summary["test"]
    methods = []
    for s in tests.values():
        for m in s["methods"]:
            if m not in methods:
                methods.append(m)
    head = ["seq", "paper VISO2-M", "paper L-VO(2D)", "paper L-VO(3D)"] + [f"ours {m}" for m in methods]
    lines = [f"# Table I (budget {summary['budget']}; train {', '.join(summary['train'])})", "",
             "t_rel % / r_rel deg/100 m (KITTI devkit metric over 100-800 m segments)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    acc = {m: [] for m in methods}
    for seq, s in tests.items():
        p2, p3 = PAPER_LVO["2d"].get(seq), PAPER_LVO["3d"].get(seq)
        row = [f"{seq} ({f(s.get('path_length_m'), 0)} m)", "-", f"{p2[0]} / {p2[1]}" if p2 else "-",
               f"{p3[0]} / {p3[1]}" if p3 else "-"]
        for m in methods:
            r = s["methods"].get(m, {})
            if r.get("t_rel") is not None:
                acc[m].append((r["t_rel"], r["r_rel"]))
            row.append("skipped" if "skipped" in r else f"{f(r.get('t_rel'))} / {f(r.get('r_rel'))}")
        lines.append("| " + " | ".join(row) + " |")
    mean = ["mean", f"{PAPER_VISO2M_MEAN[0]} / {PAPER_VISO2M_MEAN[1]}", "6.27 / 3.39", "2.73 / 1.62"]
    for m in methods:
        v = acc[m]
        mean.append(f"{f(float(np.mean([a for a, _ in v])))} / {f(float(np.mean([b for _, b in v])))}"
                    if v else "- / -")
    lines.append("| " + " | ".join(mean) + " |")
    lines += ["", "Paper: Zhao et al., IROS 2018, Table I (trained on KITTI 00, 02, 08, 09; the mean "
              "over 03-07 and 10). Ours: `hybrid-vo compare` on the frames run (summary.json)."]
    if any(s.get("short_run") for s in tests.values()):
        head2 = ["seq", "frames", "m"] + [f"{m} t_err m/fr / scale % / r_err deg/fr / drift %" for m in methods]
        lines += ["", "## Per-frame errors (runs shorter than 100 m have no t_rel / r_rel)", "",
                  "| " + " | ".join(head2) + " |", "|" + "---|" * len(head2)]
        for seq, s in tests.items():
            row = [seq, f"{s['frames'][0]}-{s['frames'][1]}", f(s.get("path_length_m"), 1)]
            for m in methods:
                r = s["methods"].get(m, {})
                pf, dr = r.get("per_frame") or {}, r.get("drift") or {}
                row.append("skipped" if "skipped" in r else
                           f"{f(pf.get('trans_err_m'), 3)} / {f(pf.get('scale_err_pct'), 1)} / "
                           f"{f(pf.get('rot_err_deg'), 3)} / {f(dr.get('drift_t_pct'), 1)}")
            lines.append("| " + " | ".join(row) + " |")
    sec = summary.get("seconds", {})
    lines += ["", "## Time per stage (s)", "", "| " + " | ".join(sec) + " |", "|" + "---|" * len(sec),
              "| " + " | ".join(f"{v:.0f}" for v in sec.values()) + " |", ""]
    return "\n".join(lines)
