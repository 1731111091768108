"""``hybrid-vo bench``: timings of the product. ``bench pipeline``: every stage of the pipeline on
one sequence (:mod:`hybrid_vo.bench.pipeline`); ``bench release``: the whole ``compare``
process against a previous release, alternately (:mod:`hybrid_vo.bench.release`);
``bench frontend``: inference time per frame of each network and flow backend
(:mod:`hybrid_vo.bench.frontend`); ``bench map``: time and memory of the dense map
(:mod:`hybrid_vo.bench.map`); ``bench synth``: rendering and export speed of the synthetic
world (:mod:`hybrid_vo.bench.synth`)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import bench_app
from hybrid_vo.cli.common import (CameraOption, FramesOption, JsonOption, PipelineConfigOption, PresetOption,
                                  RootOption, SeqOption, SizeOption)



@bench_app.command("pipeline")
def bench_pipeline_command(
    seq: SeqOption = "05",
    root: RootOption = None,
    camera: CameraOption = 2,
    frames: FramesOption = None,
    size: SizeOption = "320x96",
    preset: PresetOption = "default",
    config: PipelineConfigOption = None,
    depth: Optional[str] = typer.Option(None, "--depth", help="depth.source instead of the config's: learned, sgbm, gt"),
    fusion: Optional[str] = typer.Option(None, "--fusion", help="fusion.mode instead of the config's: batch or isam2"),
    threads: int = typer.Option(1, "--threads", help="torch and OpenCV threads (1 is fastest on a busy 2-core CPU)"),
    serial: bool = typer.Option(False, "--serial", help="PnP after the networks instead of beside them (run.parallel off)"),
    as_json: JsonOption = False,
) -> None:
    """Median milliseconds per frame pair of every stage, their sum, the measured wall time per
    pair and each method's frames/s, on one sequence (the synthetic world's frames 0-99 by
    default). Fusion is batch LM at the end by default: its cost is shown per pair."""
    import json

    import cv2

    from hybrid_vo.datasets.factory import open_sequence, resolve_root
    from hybrid_vo.datasets.selection import parse_frames, parse_size
    from hybrid_vo.bench.pipeline import bench_pipeline, format_bench
    from hybrid_vo.odometry.config import load_pipeline_config

    cv2.setNumThreads(threads)
    over = {k: v for k, v in (("depth.source", depth), ("fusion.mode", fusion)) if v is not None}
    cfg = load_pipeline_config(preset, str(config) if config else None, overrides=over)
    cfg.run.torch_threads = threads
    cfg.run.parallel = cfg.run.parallel and not serial
    fr = parse_frames(frames)
    if fr is None and resolve_root(root)[0] is None:
        fr = (0, 100)
    out = bench_pipeline(open_sequence(seq, root=root, camera=camera, frames=fr, size=parse_size(size)), cfg)
    typer.echo(json.dumps(out, indent=2) if as_json else format_bench(out))


@bench_app.command("release")
def bench_release_command(
    rev: str = typer.Option(..., "--rev", help="the previous release (a git revision of this checkout)"),
    runs: int = typer.Option(3, "--runs", help="counted runs of each side, after one warm-up each (at least 3)"),
    seq: SeqOption = "05",
    frames: str = typer.Option("0:300", "--frames", help="A:B frames of the sequence ('' = all of it)"),
    root: RootOption = None,
    size: SizeOption = "320x96",
    methods: str = typer.Option("fused", "--methods", help="compare's --methods"),
    preset: str = typer.Option("default", "--preset", help="the checkout's preset(s), comma list (fast,default,accurate)"),
    config: PipelineConfigOption = None,
    out: Path = typer.Option(Path("runs/bench_release"), "--out", help="folder of the trees, runs, runs.log, bench.json"),
) -> None:
    """Frames/s of "hybrid-vo compare" (the whole process) of this checkout against a previous
    release, in alternating runs; the ratio is the median of the per-round ratios."""
    from hybrid_vo.bench.release import ReleaseBench, bench_release, format_release_bench

    b = ReleaseBench(rev=rev, runs=runs, seq=seq, frames=frames, root=str(root) if root else None, size=size,
                     methods=methods, presets=tuple(p.strip() for p in preset.split(",") if p.strip()),
                     config=str(config) if config else None)
    res = bench_release(b, out, progress=lambda s: typer.echo(s, err=True))
    typer.echo(format_release_bench(res, runs))


@bench_app.command("frontend")
def bench_frontend_command(
    seq: SeqOption = "05",
    root: RootOption = None,
    camera: CameraOption = 2,
    size: SizeOption = "320x96",
    threads: int = typer.Option(1, "--threads", help="torch and OpenCV threads (the pipeline's setting is 1)"),
    repeats: int = typer.Option(30, "--repeats", help="timed calls of each network or backend"),
    rounds: int = typer.Option(3, "--rounds", help="alternating rounds the networks' calls are spread over"),
    depth_weights: Optional[List[Path]] = typer.Option(None, "--depth-weights", help="depth checkpoint to time, "
                                                       "repeatable (default: the shipped weights)"),
    json_out: Optional[Path] = typer.Option(None, "--json-out", help="also write the timings to this JSON file"),
    as_json: JsonOption = False,
) -> None:
    """Inference time per frame (median and 90th percentile wall time, median CPU time) of the
    depth and L-VO networks on each backend (torch, ONNX Runtime) and of every flow backend, on
    the first frame pair of the sequence (the synthetic world by default)."""
    import json

    import cv2
    import torch

    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.datasets.selection import parse_size
    from hybrid_vo.bench.frontend import bench_frontend, format_frontend_bench
    from hybrid_vo.errors import InputError
    from hybrid_vo.io.atomic import write_json_atomic

    if min(threads, repeats, rounds) < 1:
        raise InputError("--threads, --repeats and --rounds must be at least 1")
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    s = open_sequence(seq, root=root, camera=camera, frames=(0, 2), size=parse_size(size))
    weights = [str(w) for w in depth_weights] if depth_weights else [None]
    res = {"size": list(s.size), "threads": threads, "images": f"{s.source} {s.name}",
           "backends": bench_frontend(s.image(0), s.image(1), s.intrinsics, weights, repeats, rounds)}
    if json_out is not None:
        write_json_atomic(json_out, res)
    header = f"front end at {s.size[0]}x{s.size[1]}, {threads} thread(s), {res['images']}:"
    typer.echo(json.dumps(res, indent=2) if as_json else format_frontend_bench(res["backends"], header))


@bench_app.command("map")
def bench_map_command(
    seq: SeqOption = "07",
    root: RootOption = None,
    frames: str = typer.Option("0:100", "--frames", help="A:B frames of the sequence"),
    size: SizeOption = "320x96",
    depth: str = typer.Option("gt", "--depth", help="depth of every frame: gt, sgbm or learned (no fallback)"),
    resolution: float = typer.Option(0.2, "--resolution", help="OctoMap voxel edge (m)"),
    voxel: float = typer.Option(0.15, "--voxel", help="TSDF voxel edge (m)"),
    max_depth: float = typer.Option(40.0, "--max-depth", help="depth beyond this (m) is not fused"),
    fusions: str = typer.Option("map", "--fusions", help="comma list: map (the whole map, as 'hybrid-vo map'), "
                                "octomap, tsdf (each alone)"),
    out: Path = typer.Option(Path("runs/bench_map"), "--out", help="folder of bench_map.json and bench_map.png"),
) -> None:
    """Time and memory of the dense map per frame (ground-truth poses; the depth loaded up front,
    so only the mapping is timed), the map's memory and the cost of extracting it."""
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.datasets.selection import parse_frames, parse_size
    from hybrid_vo.errors import InputError
    from hybrid_vo.bench.map import format_map_fusion, load_map_frames, parse_fusions, plot_map_bench, time_map_fusion
    from hybrid_vo.io.atomic import write_json_atomic
    from hybrid_vo.mapping.map_builder import MapConfig
    from hybrid_vo.mapping.occupancy import OccupancyConfig
    from hybrid_vo.mapping.points import DepthFilter
    from hybrid_vo.mapping.tsdf import TSDFConfig

    kinds = parse_fusions(fusions)
    if depth not in ("gt", "sgbm", "learned"):
        raise InputError(f"--depth takes gt, sgbm or learned, got {depth!r}")
    wh = parse_size(size)
    s = open_sequence(seq, root=root, frames=parse_frames(frames), size=wh, root_only=True)
    loaded = load_map_frames(s, depth)
    cfg = MapConfig(filter=DepthFilter(max_depth=max_depth), occupancy=OccupancyConfig(resolution=resolution),
                    tsdf=TSDFConfig(voxel_size=voxel, depth_max=max_depth))
    res = {}
    for kind in kinds:
        res[kind] = time_map_fusion(kind, loaded, s.intrinsics, cfg)
        typer.echo(format_map_fusion(kind, res[kind], wh))
    write_json_atomic(out / "bench_map.json", {"sequence": seq, "source": s.source, "size": list(wh), "depth": depth,
                                               "fusions": kinds, "results": res})
    plot_map_bench(res, out / "bench_map.png", f"map cost, sequence {seq} ({s.source}) at {wh[0]}x{wh[1]}, "
                   f"depth {depth}")
    typer.echo(f"wrote {out / 'bench_map.json'} and {out / 'bench_map.png'}", err=True)


@bench_app.command("synth")
def bench_synth_command(
    sizes: str = typer.Option("320x96,1241x376", "--sizes", help="comma list of render sizes WxH"),
    runs: int = typer.Option(5, "--runs", help="render runs per size (the median is reported)"),
    frames: int = typer.Option(0, "--frames", help="frames per render run (0: 40 at small sizes, 8 at full size)"),
    export_frames: int = typer.Option(200, "--export-frames", help="frames of the 320x96 export run (0: skip it)"),
    workers: int = typer.Option(2, "--workers", help="render processes of the export"),
    json_out: Optional[Path] = typer.Option(None, "--json-out", help="also write the results to this JSON file"),
    preview: Optional[Path] = typer.Option(None, "--preview", help="only write a contact sheet PNG of one full-size "
                                           "frame (left, right, depth, flow, moving cars) here"),
) -> None:
    """Frames/s of rendering the synthetic world (both cameras, depth, flow) per size, and of a
    whole 320x96 export with its file writes; wall clock and process CPU."""
    import os

    from hybrid_vo.datasets.selection import parse_size
    from hybrid_vo.errors import InputError
    from hybrid_vo.bench.synth import bench_export, bench_render, format_export, format_render
    from hybrid_vo.io.atomic import write_json_atomic

    if preview is not None:
        import cv2

        from hybrid_vo.io.atomic import write_atomic
        from hybrid_vo.synth.preview import render_contact_sheet

        sheet = render_contact_sheet()
        typer.echo(str(write_atomic(preview, lambda tmp: cv2.imwrite(str(tmp), sheet))))
        return
    if min(runs, workers) < 1 or frames < 0 or export_frames < 0:
        raise InputError("--runs and --workers must be at least 1, --frames and --export-frames at least 0")
    res = {"load_average_before": os.getloadavg(), "cpu_count": os.cpu_count(), "render": [], "export": []}
    for text in sizes.split(","):
        wh = parse_size(text)
        res["render"].append(bench_render(wh, frames or (40 if wh[0] * wh[1] <= 320 * 96 * 2 else 8), runs))
        typer.echo(format_render(res["render"][-1]))
    if export_frames:
        res["export"].append(bench_export((320, 96), export_frames, workers))
        typer.echo(format_export(res["export"][-1]))
    res["load_average_after"] = os.getloadavg()
    typer.echo(f"load average before/after: {res['load_average_before'][0]:.1f} / "
               f"{res['load_average_after'][0]:.1f} on {res['cpu_count']} CPUs")
    if json_out is not None:
        write_json_atomic(json_out, res)
