"""``hybrid-vo reproduce``: the paper's protocol on a KITTI root in one call.

Stages (each resumable; OUT/state.json records the finished ones and their seconds):

1. depth: self-supervised stereo training of the depth network on the training sequences
   (``hybrid_vo.frontend.depth_train``; SGBM teacher and synthetic worlds optional), from the
   shipped weights (fine-tuning) or from scratch;
2. flow: DIS (nothing to train) or the learned flow fine-tuned on the training pairs;
3. lvo: L-VO trained on the training pairs with the pipeline's own flow and the new depth
   (``hybrid_vo.lvo.train``), on their ground-truth poses;
4. calibrate: the PnP, L-VO and road streams' covariance multipliers from the held-out tail of
   each training sequence (median block NEES over the chi2(3) median; the road's length NEES over
   the chi2(1) median), written to OUT/config.yaml;
5. test: ``compare`` (:func:`hybrid_vo.eval.compare.run_compare`) on each test sequence with
   the new weights and config.

Outputs: OUT/table1.md, OUT/summary.json, OUT/config.yaml, OUT/weights/ (with model cards).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from hybrid_vo.config import save_config
from hybrid_vo.errors import InputError
from hybrid_vo.eval.compare import clean_json, run_compare
from hybrid_vo.frontend.flow_train import export_flow_weights
from hybrid_vo.io.atomic import write_json_atomic
from hybrid_vo.reproduce.calibration import stage_calibrate
from hybrid_vo.reproduce.plan import BUDGETS, Budget, Options, split_calibration, survey
from hybrid_vo.reproduce.recipes import depth_config, flow_config, lvo_config, shipped_weights
from hybrid_vo.reproduce.report import estimate_stages, format_estimate, table1
from hybrid_vo.reproduce.state import RunState

log = logging.getLogger(__name__)
STAGES = ("depth", "flow", "lvo", "calibrate", "test")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _device() -> tuple[str, int]:
    import torch

    if torch.cuda.is_available():
        return "cuda", torch.cuda.device_count()
    return "cpu", 0


# -- the plan --------------------------------------------------------------------------------

def make_plan(opt: Options, budget: Budget) -> dict:
    """Per sequence what it is used for: depth fit entries (stereo), L-VO fit entries (poses),
    calibration entries (held-out tails), test sequences; with the notes on what was skipped."""
    root = Path(opt.root)
    notes: list[str] = []
    train, calib_entries, depth_fit, lvo_fit, flow_fit = [], [], [], [], []
    for s in opt.train:
        info = survey(root, s, opt.camera)
        notes += info.notes
        fit, cal = split_calibration(info, budget.calib_fraction)
        e_fit = info.entry(*fit)
        row = {"seq": s, "camera": info.camera, "frames": [info.a, info.b - 1], "stereo": info.stereo,
               "poses": info.poses, "fit_frames": [fit[0], fit[1] - 1],
               "calib_frames": None if cal is None else [cal[0], cal[1] - 1]}
        train.append(row)
        flow_fit.append(e_fit)
        if info.stereo:
            depth_fit.append(e_fit)
        else:
            notes.append(f"{s}: camera {info.camera} has no right camera: skipped for stereo depth training")
        if info.poses:
            lvo_fit.append(e_fit)
        else:
            notes.append(f"{s}: no ground-truth poses (poses/{s}.txt): it cannot be trained on for L-VO")
        if cal is not None:
            calib_entries.append({"seq": s, "entry": info.entry(*cal), "stereo": info.stereo,
                                  "poses": info.poses, "camera": info.camera, "frames": list(cal)})
    test = []
    for s in opt.test:
        info = survey(root, s, opt.camera)
        notes += info.notes
        b = info.b if not budget.test_frames else min(info.b, info.a + budget.test_frames)
        test.append({"seq": s, "camera": info.camera, "frames": [info.a, b], "poses": info.poses})
        if not info.poses:
            notes.append(f"{s}: no ground-truth poses: compare writes the poses but no errors")
    leaked = sorted(set(opt.train) & set(opt.test))
    if leaked:
        raise InputError(f"--train and --test share {', '.join(leaked)}: a test sequence must not be trained on")
    if not depth_fit and not opt.synthetic:
        notes.append("no training sequence has stereo: the depth network is kept as it is")
    if not lvo_fit:
        notes.append("no training sequence has poses: L-VO is kept as it is")
    return {"train": train, "test": test, "depth_fit": depth_fit, "lvo_fit": lvo_fit,
            "flow_fit": flow_fit, "calib": calib_entries, "notes": notes}


def _train(kind: str, cfg, out: Path, resume: bool, n_gpus: int) -> None:
    """Run ``hybrid-vo train KIND`` on ``cfg`` (its YAML in OUT/KIND/train.yaml): in this
    process, or under torchrun on several GPUs."""
    out.mkdir(parents=True, exist_ok=True)
    yaml_path = out / "train.yaml"
    save_config(cfg, yaml_path)
    if n_gpus > 1 and "WORLD_SIZE" not in os.environ:
        cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={n_gpus}",
               "-m", "hybrid_vo.cli", "train", kind, "--config", str(yaml_path), "--out", str(out)]
        if resume:
            cmd.append("--resume")
        _say("reproduce: " + " ".join(cmd))
        r = subprocess.run(cmd)
        if r.returncode != 0:
            raise InputError(f"{kind} training under torchrun failed (exit {r.returncode})", out)
        return
    if kind == "depth":
        from hybrid_vo.frontend.depth_train import train_depth

        train_depth(cfg, out, resume=resume)
    elif kind == "flow":
        from hybrid_vo.frontend.flow_train import train_flow

        train_flow(cfg, out, resume=resume)
    else:
        from hybrid_vo.lvo.train import train_lvo

        train_lvo(cfg, out, resume=resume, log=_say)


def _resumable(out: Path) -> bool:
    return (out / "last.pt").is_file()


# -- stages ----------------------------------------------------------------------------------

def stage_depth(opt, budget, plan, out: Path, device, n_gpus) -> dict:
    wdir = out / "weights"
    wdir.mkdir(parents=True, exist_ok=True)
    if not plan["depth_fit"] and not opt.synthetic:
        shutil.copyfile(shipped_weights("depth"), wdir / "depth.pt")
        _card(wdir / "depth.md", "depth network (not retrained)",
              ["No training sequence has stereo; these are the shipped weights."], {})
        return {"weights": "weights/depth.pt", "trained": False}
    cfg = depth_config(opt, budget, plan, device)
    run = out / "depth"
    _train("depth", cfg, run, _resumable(run), n_gpus)
    from hybrid_vo.frontend.depth import export_depth_weights

    hist = json.loads((run / "history.json").read_text())
    metrics = {k: v for k, v in hist[-1].items() if k.startswith("val_")}
    export_depth_weights(run / "last.pt", wdir / "depth.pt", metrics=metrics)
    _card(wdir / "depth.md", "monocular depth network (reproduce)",
          [f"Data: stereo pairs of {', '.join(plan['depth_fit']) or 'none'} under {opt.root} "
           f"(SEQ/CAMERA/FRAMES); SGBM teacher {'on' if opt.sgbm_teacher else 'off'}; synthetic worlds "
           f"{'on' if opt.synthetic else 'off'}; {'fine-tuned from the shipped weights' if opt.init == 'shipped' else 'from scratch'}.",
           f"Schedule: budget {budget.name}: {hist[-1]['epoch'] + 1} epochs, {hist[-1]['step']} steps, "
           f"{hist[-1]['wall_s']:.0f} s.",
           "Validation (val_absrel_sgbm): metric AbsRel against SGBM on the held-out calibration frames."],
          metrics)
    return {"weights": "weights/depth.pt", "trained": True, "epochs": hist[-1]["epoch"] + 1,
            "steps": hist[-1]["step"], "val": metrics, "pairs_entries": plan["depth_fit"]}


def stage_flow(opt, budget, plan, out: Path, device, n_gpus) -> dict:
    if opt.flow == "dis":
        return {"flow": "dis", "trained": False}
    cfg = flow_config(opt, budget, plan, device)
    run = out / "flow"
    _train("flow", cfg, run, _resumable(run), n_gpus)

    hist = json.loads((run / "history.json").read_text())
    export_flow_weights(run / "last.pt", out / "weights" / "flow.pt")
    _card(out / "weights" / "flow.md", "learned flow (reproduce)",
          [f"Data: photometric loss on the pairs of {', '.join(plan['flow_fit'])} under {opt.root}.",
           f"Schedule: budget {budget.name}: {hist[-1]['epoch'] + 1} epochs, {hist[-1]['step']} steps.",
           "config.yaml runs it (flow.name: learned, flow.weights: this file)."], {})
    return {"flow": "learned", "trained": True, "weights": "weights/flow.pt"}


def stage_lvo(opt, budget, plan, out: Path, device, n_gpus) -> dict:
    wdir = out / "weights"
    if not plan["lvo_fit"]:
        shutil.copyfile(shipped_weights("lvo"), wdir / "lvo_3d.pt")
        _card(wdir / "lvo_3d.md", "L-VO(3D) (not retrained)",
              ["No training sequence has poses; these are the shipped weights."], {})
        return {"weights": "weights/lvo_3d.pt", "trained": False}
    run = out / "lvo"
    cfg = lvo_config(opt, budget, plan, device, str(wdir / "depth.pt"), out)
    _train("lvo", cfg, run, _resumable(run), n_gpus)
    summ = json.loads((run / "summary.json").read_text())
    shutil.copyfile(run / "lvo_3d.pt", wdir / "lvo_3d.pt")
    _card(wdir / "lvo_3d.md", "L-VO(3D) (reproduce)",
          [f"Data: {summ['train_pairs']} training pairs of {', '.join(plan['lvo_fit'])} under {opt.root} "
           f"(the pipeline's {opt.flow} flow and the new depth network's depth), ground-truth poses; "
           f"{summ['val_pairs']} validation pairs (held-out calibration frames).",
           f"Schedule: budget {budget.name}: {summ['epochs_done']} epochs, {summ['steps']} steps, batch "
           f"{cfg.batch_size}, lr {cfg.lr} x {cfg.lr_decay}/epoch, {summ['wall_s']:.0f} s; "
           f"{'fine-tuned from the shipped weights' if cfg.init_weights else 'from scratch'}."],
          summ.get("val", {}))
    return {"weights": "weights/lvo_3d.pt", "trained": True, "epochs": summ["epochs_done"],
            "steps": summ["steps"], "train_pairs": summ["train_pairs"], "val_pairs": summ["val_pairs"],
            "val": summ.get("val", {})}


def stage_test(opt, budget, plan, out: Path, state: RunState) -> dict:
    """compare on each test sequence; a finished sequence (OUT/test/NN/summary.json recorded
    in the stage's partial results) is not run again."""
    from tqdm import tqdm

    done = state.data["stages"].setdefault("test", {}).setdefault("finished", {})
    for t in tqdm(plan["test"], desc="test", disable=False, leave=True):
        s = t["seq"]
        if s in done and (out / "test" / s / "summary.json").is_file():
            continue
        t0 = time.monotonic()
        run_compare(s, root=opt.root, camera=t["camera"], frames=tuple(t["frames"]), size=tuple(opt.size),
                    methods=list(opt.methods), out=out / "test" / s, config=out / "config.yaml",
                    progress=True)
        done[s] = time.monotonic() - t0
        state.save()
    return {s: json.loads((out / "test" / s / "summary.json").read_text()) for s in (t["seq"] for t in plan["test"])}


def _card(path: Path, title: str, lines: list[str], metrics: dict) -> None:
    text = [f"# {title}", "", *[f"- {x}" for x in lines]]
    if metrics:
        text += ["", "## Metrics", ""] + [f"- {k}: {v:.4g}" if isinstance(v, (int, float)) else f"- {k}: {v}"
                                          for k, v in metrics.items()]
    text += ["", "Written by `hybrid-vo reproduce` (OUT/state.json holds the run's options).", ""]
    path.write_text("\n".join(text))


# -- the command -----------------------------------------------------------------------------

def reproduce(opt: Options, out: str | Path, resume: bool = False, estimate: bool = True) -> dict:
    """Run the stages not yet finished in ``out`` and write table1.md and summary.json;
    returns the summary."""
    _check_options(opt)
    budget = BUDGETS[opt.budget]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state = RunState(out / "state.json", dataclasses.asdict(opt), resume)
    plan = make_plan(opt, budget)
    for n in plan["notes"]:
        _say(f"reproduce: note: {n}")
    device, n_gpus = _device()
    _say(f"reproduce: budget {budget.name}, device {device}" + (f" x {n_gpus}" if n_gpus > 1 else ""))
    est = state.data.get("estimate")
    if estimate and est is None:
        est = estimate_stages(opt, budget, plan, device)
        state.data["estimate"] = est
        state.save()
    if est:
        _say(format_estimate(est))
    t_all = time.monotonic()
    for i, name in enumerate(STAGES, 1):
        if state.done(name):
            _say(f"reproduce: [{i}/{len(STAGES)}] {name}: done ({state.seconds()[name]:.0f} s), skipped")
            continue
        _say(f"reproduce: [{i}/{len(STAGES)}] {name} ...")
        with state.stage(name) as box:
            if name == "depth":
                box["result"] = stage_depth(opt, budget, plan, out, device, n_gpus)
            elif name == "flow":
                box["result"] = stage_flow(opt, budget, plan, out, device, n_gpus)
            elif name == "lvo":
                box["result"] = stage_lvo(opt, budget, plan, out, device, n_gpus)
            elif name == "calibrate":
                box["result"] = stage_calibrate(opt, budget, plan, out)
            else:
                stage_test(opt, budget, plan, out, state)
                box["result"] = {"sequences": [t["seq"] for t in plan["test"]]}
        _say(f"reproduce: [{i}/{len(STAGES)}] {name}: {state.seconds()[name]:.0f} s")
    summary = _summary(opt, out, budget, state, plan, est, time.monotonic() - t_all)
    (out / "table1.md").write_text(table1(summary))

    write_json_atomic(out / "summary.json", summary)
    return summary


def _check_options(opt: Options) -> None:
    """InputError for an unknown budget, init or flow, a root without sequences/, or no train
    or test sequence."""
    if opt.budget not in BUDGETS:
        raise InputError(f"--budget must be one of {', '.join(BUDGETS)}, got {opt.budget!r}")
    for key, allowed in (("init", ("shipped", "scratch")), ("flow", ("dis", "learned"))):
        if getattr(opt, key) not in allowed:
            raise InputError(f"--{key} must be one of {', '.join(allowed)}, got {getattr(opt, key)!r}")
    root = Path(opt.root)
    if not (root / "sequences").is_dir():
        raise InputError("not a KITTI odometry root (no sequences/ folder)", root)
    if not opt.train or not opt.test:
        raise InputError("--train and --test each need at least one sequence")


def _summary(opt: Options, out: Path, budget: Budget, state: RunState, plan: dict, est, wall_s: float) -> dict:
    """summary.json of a reproduce run: the test sequences' compare summaries, the stages'
    seconds, results and weights, the plan and the estimate (JSON-clean)."""
    tests = {t["seq"]: json.loads((out / "test" / t["seq"] / "summary.json").read_text()) for t in plan["test"]}
    return clean_json({"train": list(opt.train), "test": tests, "budget": budget.name,
                       "seconds": state.seconds(), "estimate_s": est, "plan": plan,
                       "calibration": state.result("calibrate"), "weights": {
                           "depth": state.result("depth").get("weights"), "lvo": state.result("lvo").get("weights"),
                           "flow": state.result("flow").get("weights", opt.flow)},
                       "depth": state.result("depth"), "lvo": state.result("lvo"), "config": "config.yaml",
                       "wall_s_this_call": wall_s})

