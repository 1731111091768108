"""Frames per second of the pipeline and of each stage on one sequence (``hybrid-vo bench
pipeline``): the median milliseconds per frame pair of every stage (read, flow, depth, PnP, skip
factors, L-VO, road, fusion), their sum, the measured wall time per pair (below the sum when PnP
runs beside the networks, ``run.parallel``) and each method's frames/s."""
from __future__ import annotations

import numpy as np

from hybrid_vo.odometry.results import STAGES


def bench_pipeline(seq, cfg) -> dict:
    """Run the pipeline of ``cfg`` (a PipelineConfig; no progress bar) on ``seq`` and return its
    timings: stage medians (ms), their sum, the wall time per pair, frames/s per method."""
    from hybrid_vo.pipeline import run_pipeline

    cfg.run.progress = False
    r = run_pipeline(seq, cfg)
    t, wall = r.streams.times, r.streams.wall
    return {"sequence": seq.name, "source": seq.source, "size": list(seq.size), "pairs": int(len(t)),
            "depth_source": r.depth_source, "fusion_mode": cfg.fusion.mode, "parallel": cfg.run.parallel,
            "stage_ms_median": r.stage_ms, "stage_sum_ms_median": float(np.median(np.nansum(t, axis=1)) * 1e3),
            "end_to_end_ms_median": float(np.median(wall) * 1e3), "end_to_end_fps": float(1.0 / np.median(wall)),
            "fps_per_method": r.fps, "notes": r.notes}


def format_bench(out: dict) -> str:
    """The timings of :func:`bench_pipeline` as lines of text."""
    lines = [f"{out['source']} {out['sequence']}, {out['pairs']} pairs at {out['size'][0]}x{out['size'][1]}, depth "
             f"{out['depth_source']}, fusion {out['fusion_mode']}, PnP "
             f"{'beside' if out['parallel'] else 'after'} the networks"]
    lines += [f"  {s:<8}{out['stage_ms_median'][s]:8.2f} ms" for s in STAGES]
    lines.append(f"  {'sum':<8}{out['stage_sum_ms_median']:8.2f} ms  (the stages one after another)")
    lines.append(f"  {'wall':<8}{out['end_to_end_ms_median']:8.2f} ms  -> {out['end_to_end_fps']:.1f} frames/s end to end")
    lines += [f"  {m:<8}{v:8.1f} frames/s" for m, v in out["fps_per_method"].items()]
    lines += [f"  note: {n}" for n in out["notes"]]
    return "\n".join(lines)
