"""``hybrid-vo eval``: score a trajectory against ground truth (``--gt --est``), or the depth
network (``eval depth``), the flow backends (``eval flow``), every method on the real clips out
of sample (``eval real``) or on synthetic worlds (``eval synthetic``). The work:
:mod:`hybrid_vo.eval.trajectory_eval`, :mod:`hybrid_vo.eval.depth_eval`,
:mod:`hybrid_vo.eval.flow_eval`, :mod:`hybrid_vo.eval.real_benchmark`,
:mod:`hybrid_vo.eval.synthetic_benchmark`."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import eval_app
from hybrid_vo.cli.common import (FramesOption, JsonOption, PipelineConfigOption, PresetOption, RootOption,
                                  SeqOption)

SYNTH_TEST = "05:2000:60,07:2001:60"  # test worlds SEQ:SEED:FRAMES, disjoint from the training seeds
SynthOption = typer.Option(SYNTH_TEST, "--synth", help="synthetic test worlds SEQ:SEED:FRAMES, comma "
                           "separated ('' = none)")
CacheOption = typer.Option(None, "--synth-cache", help="cache of the synthetic worlds (default $HYBRID_VO_CACHE/synth)")
ThreadsOption = typer.Option(1, "--threads", help="torch threads")


@eval_app.callback()
def eval_command(
    ctx: typer.Context,
    gt: Optional[Path] = typer.Option(None, "--gt", help="Ground-truth poses (KITTI format, or TUM), or a folder "
                                      "of NN.txt files (with --est a folder: every sequence in both is scored)."),
    est: Optional[Path] = typer.Option(None, "--est", help="Estimated poses, one per ground-truth frame (or a folder)."),
    align: str = typer.Option("se3", "--align", help="Alignment for ATE: none, scale, se3 or sim3. "
                              "t_rel/r_rel are the devkit's, always on the unaligned estimate."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
    frames: Optional[str] = typer.Option(None, "--frames", help="A:B: score ground-truth frames A..B-1 "
                                         "only (when --est covers a clip of the sequence)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write a bird's-eye trajectory PNG here "
                                        "(and the errors vs length/speed next to it, *_errors.png)."),
):
    """KITTI odometry metric (t_rel %, r_rel deg/100 m, exactly as the devkit), ATE, RPE,
    per-step scale error and end-point drift of --est against --gt; or a subcommand: depth
    (the depth network's metrics), flow (the flow backends' EPE and photometric error).

    Frame k of --est is frame k of --gt. Runs shorter than 100 m have no KITTI segments (t_rel and r_rel are null): read the end-point drift for those.
    """
    if ctx.invoked_subcommand is not None:
        return
    import json

    from hybrid_vo.datasets.selection import parse_frames
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval import trajectory_eval as te

    if gt is None or est is None:
        raise InputError("eval needs --gt and --est (or a subcommand: depth, flow; see hybrid-vo eval --help)")
    if gt.is_dir() or est.is_dir():
        res = te.evaluate_folders(gt, est, align)
        typer.echo(json.dumps(res) if as_json else te.format_folders(res))
        return
    res = te.evaluate_files(gt, est, align, frames=parse_frames(frames), plot=plot)
    typer.echo(json.dumps(res) if as_json else te.format_result(res))


@eval_app.command("depth")
def eval_depth_command(
    weights: Optional[Path] = typer.Option(None, "--weights", help="depth checkpoint (default: the shipped weights)"),
    root: RootOption = None,
    seq: SeqOption = "00",
    frames: FramesOption = "0:10",
    synth: str = SynthOption,
    synth_cache: Optional[Path] = CacheOption,
    synth_traj: str = typer.Option("", "--synth-traj", help="synthetic worlds along real KITTI trajectories "
                                   "SEQ:SEED:A:B (frames A..B-1), comma separated; poses from --poses"),
    poses: Optional[Path] = typer.Option(None, "--poses", help="folder of KITTI pose files for --synth-traj "
                                         "(default: ROOT/poses)"),
    no_sgbm: bool = typer.Option(False, "--no-sgbm", help="skip the SGBM reference rows"),
    threads: int = ThreadsOption,
    out: Path = typer.Option(Path("runs/eval_depth"), "--out", help="output folder"),
    as_json: bool = typer.Option(False, "--json", help="print the report as JSON instead of a table"),
) -> None:
    """Depth metrics (AbsRel, SqRel, RMSE, RMSE log, delta < 1.25^k; metric and median-scaled;
    by ground-truth depth band) of the learned network and SGBM: KITTI frames with velodyne
    scans (camera 2, full resolution, Garg crop) and synthetic test worlds (exact depth,
    320x96). Writes OUT/eval_depth.json and OUT/eval_depth.png."""
    import json

    import torch

    from hybrid_vo.cli.common import note

    from hybrid_vo.datasets.selection import parse_frames, parse_seq
    from hybrid_vo.datasets.factory import resolve_root
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.depth_eval import format_depth_report, parse_worlds, run_depth_eval

    torch.set_num_threads(max(1, threads))
    kroot, _ = resolve_root(root)
    traj = [w.strip() for w in synth_traj.split(",") if w.strip()]
    pose_dir = poses if poses is not None else (Path(kroot) / "poses" if kroot is not None else None)
    if traj and (pose_dir is None or not Path(pose_dir).is_dir()):
        raise InputError("--synth-traj needs KITTI pose files: give --poses or a --root with poses/", pose_dir)
    rep = run_depth_eval(out, weights=weights, root=kroot, seq=parse_seq(seq), frames=parse_frames(frames),
                         worlds=parse_worlds(synth), cache=synth_cache, sgbm=not no_sgbm, log=note,
                         trajectory_worlds=traj, pose_dir=pose_dir)
    typer.echo(json.dumps(rep) if as_json else format_depth_report(rep))
    note(f"eval depth: wrote {out / 'eval_depth.json'} and {out / 'eval_depth.png'}")


@eval_app.command("depth-noise")
def eval_depth_noise_command(
    synth: Optional[List[str]] = typer.Option(None, "--synth", help="L-VO training world SEQ:SEED:N[:OFFSET] (frames "
                                              "OFFSET.. of the real trajectory of SEQ), repeatable "
                                              "(default: 00:0:120 and 08:1:120:813)"),
    root: RootOption = None,
    real: str = typer.Option("", "--real", help="KITTI clips with velodyne SEQ/CAMERA, comma separated (under --root)"),
    out: Path = typer.Option(Path("runs/depth_noise.json"), "--out", help="JSON file of the results"),
) -> None:
    """The learned depth's error against ground truth as L-VO's depth augmentation models it:
    per-frame scale (mean, spread, frame to frame) and smooth shape error, raw and after the
    road depth factor."""
    import json

    from hybrid_vo.cli.common import note
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.depth_noise import depth_error_model, parse_window
    from hybrid_vo.eval.flow_eval import parse_real
    from hybrid_vo.io.atomic import write_json_atomic
    from hybrid_vo.lvo.train_data import synthetic_world

    windows = [parse_window(e) for e in (synth or ["00:0:120", "08:1:120:813"])]
    clips = parse_real(real)
    if clips and root is None:
        raise InputError("--real names KITTI clips: give their --root")
    res = {}
    for sq, seed, n, off in windows:
        label = f"{sq}:{seed}:{n}" + (f":{off}" if off else "")
        res[f"synthetic {label}"] = depth_error_model(synthetic_world(sq, seed, (320, 96), n, off, progress=False), label)
        note(f"{label}: {json.dumps(res[f'synthetic {label}'])}")
    for sq, cam in clips:
        seq = open_sequence(sq, root=root, camera=cam, size=(320, 96), root_only=True)
        res[f"kitti {sq}/{cam}"] = depth_error_model(seq, f"{sq}/{cam}")
        note(f"{sq}/{cam}: {json.dumps(res[f'kitti {sq}/{cam}'])}")
    write_json_atomic(out, res)
    typer.echo(json.dumps(res, indent=2))


@eval_app.command("flow")
def eval_flow_command(
    weights: Optional[Path] = typer.Option(None, "--weights", help="learned flow checkpoint (default: the shipped weights)"),
    synth: str = SynthOption,
    synth_cache: Optional[Path] = CacheOption,
    root: RootOption = None,
    real: str = typer.Option("00/2,09/2", "--real", help="real KITTI clips SEQ/CAMERA, comma separated ('' = none)"),
    backends: str = typer.Option("dis_fast,dis_medium,learned", "--backends", help="comma list of dis_fast, dis_medium, learned"),
    fb_thresh: float = typer.Option(1.0, "--fb-thresh", help="forward-backward check threshold (px)"),
    strides: str = typer.Option("", "--strides", help="frame skips to score too on the synthetic worlds, e.g. 2,3 "
                                "(pairs k -> k+s: larger displacements, as the skip factors see them)"),
    moving_cars: int = typer.Option(0, "--moving-cars", help="moving cars per 1000 frames in the synthetic worlds "
                                    "(worlds of their own; 0: the test worlds as shipped)"),
    threads: int = ThreadsOption,
    out: Path = typer.Option(Path("runs/eval_flow"), "--out", help="output folder"),
    as_json: bool = typer.Option(False, "--json", help="print the report as JSON instead of a table"),
) -> None:
    """Flow EPE and KITTI outlier rate against the exact flow of synthetic test worlds (320x96),
    with forward-backward coverage, by true displacement and on moving objects, also over frame
    skips (--strides), and the photometric warp error on real KITTI pairs, per backend. Writes OUT/eval_flow.json and OUT/eval_flow.png."""
    import json

    import torch

    from hybrid_vo.cli.common import note
    from hybrid_vo.datasets.factory import resolve_root
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.depth_eval import parse_worlds
    from hybrid_vo.eval.flow_eval import format_flow_report, parse_real, run_flow_eval

    torch.set_num_threads(max(1, threads))
    if fb_thresh <= 0:
        raise InputError(f"--fb-thresh must be > 0 px, got {fb_thresh}")
    names = [b.strip() for b in backends.split(",") if b.strip()]
    kroot, _ = resolve_root(root)
    try:
        skips = [int(x) for x in strides.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--strides expects a comma list of integers, got {strides!r}")
    rep = run_flow_eval(out, weights=weights, worlds=parse_worlds(synth), cache=synth_cache, root=kroot,
                        real=parse_real(real), fb_thresh=fb_thresh, backends=names, log=note, strides=skips,
                        moving_cars=moving_cars)
    typer.echo(json.dumps(rep) if as_json else format_flow_report(rep))
    note(f"eval flow: wrote {out / 'eval_flow.json'} and {out / 'eval_flow.png'}")


@eval_app.command("real")
def eval_real_command(
    data: Path = typer.Option(..., "--data", help="development data root holding kitti/ and kitti_raw/"),
    weights: Optional[List[Path]] = typer.Option(None, "--weights", help="depth checkpoint, repeatable (folds): each "
                                                 "clip runs with the first that never trained or validated on it "
                                                 "(default: the shipped weights)"),
    methods: str = typer.Option("baseline,pnp,lvo,road,fused,stereo", "--methods", help="comma list of baseline, pnp, lvo, road, "
                                "fused, stereo"),
    reference: str = typer.Option("stereo_ba", "--reference", help="the raw drive's pseudo ground truth: "
                                  "stereo_ba (bundle-adjusted) or stereo_pnp (frame to frame)"),
    preset: PresetOption = "default",
    config: PipelineConfigOption = None,
    clips: str = typer.Option("", "--clips", help="comma list of the clips to score ('raw 0001', 01, 02, 08, 09; "
                              "default: all)"),
    out: Path = typer.Option(Path("runs/eval_real"), "--out", help="output folder"),
    as_json: JsonOption = False,
) -> None:
    """Out-of-sample per-pair scale error on the real clips: KITTI 01 (0-50), 02, 08, 09 against
    their ground truth, the raw drive 2011_09_26_drive_0001 against a stereo pseudo ground
    truth (its own error on the clips with ground truth is printed); monocular methods read the
    left camera. Writes OUT/real.md and OUT/real.json."""
    import json

    from hybrid_vo.eval.compare import parse_methods
    from hybrid_vo.eval.real_benchmark import format_real, run_real_benchmark, select_clips
    from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS

    ms = parse_methods(methods)
    ws = [str(w) for w in weights] if weights else [str(DEFAULT_WEIGHTS)]
    res = run_real_benchmark(data, ws, out, methods=ms, config=str(config) if config else None,
                             reference=reference, clips=select_clips(clips), preset=preset)
    typer.echo(json.dumps(res) if as_json else format_real(res, ms))


@eval_app.command("synthetic")
def eval_synthetic_command(
    seqs: str = typer.Option("03,04,05,06,07,10", "--seqs",
                             help="comma list of world ids (default: the paper's test sequences)"),
    frames: int = typer.Option(300, "--frames", help="frames per world (a world's trajectory may be shorter)"),
    seed: int = typer.Option(0, "--seed", help="world seed"),
    trajectories: Optional[Path] = typer.Option(None, "--trajectories", help="folder of KITTI pose files: worlds laid "
                                                "along these real trajectories (SEQ.txt) instead of generated drives"),
    methods: str = typer.Option("baseline,pnp,lvo,road,fused", "--methods", help="comma list of baseline, pnp, "
                                "lvo, road, fused"),
    preset: PresetOption = "default",
    config: PipelineConfigOption = None,
    baseline_camera: str = typer.Option("road", "--baseline-camera", help="the fixed-height baseline's camera: road "
                                        "(the road stream's) or paper (the paper's VISO2-M 1.7 m, -0.03 rad)"),
    out: Path = typer.Option(Path("runs/eval_synthetic"), "--out", help="output folder"),
    as_json: JsonOption = False,
) -> None:
    """Every method on synthetic worlds, Table-I style: t_rel % / r_rel deg/100 m (KITTI devkit),
    each stream's NEES, the mean row and whether fused is at or below the best single stream per
    world. Worlds are rendered once and cached; writes OUT/report.md, OUT/report.json and each
    world's compare outputs under OUT/NN/."""
    import json

    from hybrid_vo.datasets.selection import parse_seqs
    from hybrid_vo.eval.compare import check_baseline_camera, parse_methods
    from hybrid_vo.eval.synthetic_benchmark import run_synthetic_benchmark

    res = run_synthetic_benchmark(parse_seqs(seqs), frames, parse_methods(methods), out,
                                  config=str(config) if config else None, seed=seed,
                                  baseline_cam=check_baseline_camera(baseline_camera), trajectories=trajectories,
                                  preset=preset)
    typer.echo(json.dumps({k: v for k, v in res.items() if k != "report_md"}) if as_json else res["report_md"])

