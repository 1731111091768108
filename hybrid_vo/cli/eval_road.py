"""``hybrid-vo eval road``: the road plane that SGBM stereo sees on the real clips, against the
camera height and pitch the road stream assumes (:mod:`hybrid_vo.eval.road_check`)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import eval_app
from hybrid_vo.cli.common import JsonOption


@eval_app.command("road")
def eval_road_command(
    data: Path = typer.Option(..., "--data", help="development data root holding kitti/ and kitti_raw/"),
    clips: str = typer.Option("", "--clips", help="comma list of the clips ('raw 0001', 01, 02, 08, 09; default: all)"),
    pitches: str = typer.Option("-0.035,-0.03,-0.02,-0.01,0", "--pitches",
                                help="fixed road pitches (rad) to run the homography along"),
    weights: Optional[Path] = typer.Option(None, "--weights", help="depth weights whose tracked road is shown "
                                           "(default: the shipped ones)"),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="RoadConfig override, e.g. --set pitch_rad=-0.02"),
    out: Path = typer.Option(Path("runs/eval_road"), "--out", help="output folder (road.json)"),
    as_json: JsonOption = False,
) -> None:
    """Per clip: SGBM's road plane per frame (pitch, height, bend) beside the road the learned
    depth tracks; per moving pair the road homography's length ratio with the true motion along
    the prior pitch, fixed pitches and SGBM's plane, and the stereo motion against the poses.
    Writes OUT/road.json."""
    import dataclasses
    import json

    from hybrid_vo.config import from_dict, parse_overrides
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.real_benchmark import open_clip, select_clips
    from hybrid_vo.eval.road_check import check_road, format_road_check, road_ahead_m
    from hybrid_vo.road import RoadConfig, road_camera
    from hybrid_vo.io.atomic import write_json_atomic

    try:
        pitch_list = [float(x) for x in pitches.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--pitches expects a comma list of numbers (rad), got {pitches!r}")
    base = from_dict(RoadConfig, parse_overrides(set_), where="--set")
    results, text = {}, []
    for clip in select_clips(clips):
        seq = open_clip(clip, data)
        h, p = road_camera(seq.source, base.camera_height_m, base.pitch_rad, seq.rig_pitch_rad)
        cfg = dataclasses.replace(base, camera_height_m=h, pitch_rad=p)
        if not results:
            text.append(f"the lowest image row meets the prior road plane ({h} m, pitch {p} rad) "
                        f"{road_ahead_m(seq.intrinsics, cfg):.1f} m ahead")
        results[clip.name] = {"camera_height_m": h, "pitch_rad": p, **check_road(seq, cfg, pitch_list, weights)}
        text.append(format_road_check(clip.name, results[clip.name], cfg))
    write_json_atomic(out / "road.json", results)
    typer.echo(json.dumps(results) if as_json else "\n".join(text) + f"\nwrote {out / 'road.json'}")
