"""The training configs of ``hybrid-vo reproduce``'s stages: the budget's schedule, the plan's
data and the user's recipe overrides (``opt.recipe``, dotted keys) on each trainer's defaults."""
from __future__ import annotations

from pathlib import Path

from hybrid_vo.config import load_config
from hybrid_vo.frontend.depth_train import DepthTrainConfig
from hybrid_vo.frontend.flow_train import FlowTrainConfig
from hybrid_vo.lvo.train_config import load_train_config
from hybrid_vo.reproduce.plan import Budget, Options


def shipped_weights(kind: str) -> str:
    """The shipped weights file of a network ("depth", "flow", "lvo")."""
    from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS
    from hybrid_vo.frontend.flow_net import DEFAULT_FLOW_WEIGHTS
    from hybrid_vo.lvo.predictor import SHIPPED

    return str({"depth": DEFAULT_WEIGHTS, "flow": DEFAULT_FLOW_WEIGHTS, "lvo": SHIPPED["3d"]}[kind])


def depth_config(opt: Options, budget: Budget, plan: dict, device: str):
    """The depth stage's training config: the budget's schedule on the plan's training pairs."""
    val = [c["entry"] for c in plan["calib"] if c["stereo"]]
    over = {"epochs": budget.depth_epochs, "batch_size": budget.depth_batch,
            "max_steps": budget.depth_max_steps, "time_limit_min": budget.depth_time_min,
            "device": device, "w_stereo": 1.0, "w_sgbm": 1.0 if opt.sgbm_teacher else 0.0,
            "w_mono": 0.0, "w_synth": 1.0 if opt.synthetic else 0.0,
            "init_weights": shipped_weights("depth") if opt.init == "shipped" else "",
            "data.kitti_root": opt.root, "data.stereo": list(plan["depth_fit"]), "data.raw_drives": [],
            "data.mono": [], "data.val": val, "data.size": list(opt.size)}
    if opt.init == "shipped":   # the shipped network's architecture
        from hybrid_vo.frontend.depth import load_depth_net

        net, _ = load_depth_net(shipped_weights("depth"))
        a = net.arch()
        over.update({"net.enc": a["enc"], "net.dec": a["dec"], "net.n_scales": a["n_scales"],
                     "net.min_depth": a["min_depth"], "net.max_depth": a["max_depth"], "net.f0": a["f0"]})
    over.update(flat_overrides(opt.recipe.get("depth", {})))
    return load_config(DepthTrainConfig, None, over)


def flow_config(opt: Options, budget: Budget, plan: dict, device: str):
    """The flow stage's training config."""
    over = {"epochs": budget.flow_epochs, "batch_size": budget.flow_batch,
            "max_steps": budget.flow_max_steps, "time_limit_min": budget.flow_time_min,
            "device": device, "w_photo": 1.0, "kitti_root": opt.root, "real_pairs": list(plan["flow_fit"]),
            "synth_worlds": [] if not opt.synthetic else FlowTrainConfig().synth_worlds,
            "synth_val": FlowTrainConfig().synth_val if opt.synthetic else "", "size": list(opt.size),
            "init_weights": shipped_weights("flow") if opt.init == "shipped" else ""}
    over.update(flat_overrides(opt.recipe.get("flow", {})))
    return load_config(FlowTrainConfig, None, over)


def lvo_config(opt: Options, budget: Budget, plan: dict, device: str, depth_weights: str, out: Path):
    """The L-VO stage's training config (its pair caches under OUT/cache/lvo)."""
    over = {"epochs": budget.lvo_epochs, "batch_size": budget.lvo_batch, "max_steps": budget.lvo_max_steps,
            "time_limit_min": budget.lvo_time_min, "device": device,
            "init_weights": shipped_weights("lvo") if opt.init == "shipped" else "",
            "data.split": "paper", "data.synth_windows": 3 if opt.synthetic else 0,
            "data.depth": "predicted", "data.real_kitti": True, "data.kitti_root": opt.root,
            "data.real_seqs": list(plan["lvo_fit"]),
            "data.real_val": [c["entry"] for c in plan["calib"] if c["poses"]],
            "data.real_depth": "predicted", "data.real_flow": opt.flow, "data.depth_weights": depth_weights,
            "data.cache_dir": str(out / "cache" / "lvo"), "data.size": list(opt.size)}
    over.update(flat_overrides(opt.recipe.get("lvo", {})))
    return load_train_config(None, over)


def flat_overrides(d: dict, prefix: str = "") -> dict:
    """{"net": {"enc": x}} -> {"net.enc": x} (recipe overrides as dotted keys)."""
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, dict):
            out.update(flat_overrides(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def base_config(opt: Options, out: Path):
    """The pipeline config with the new weights (depth, L-VO; learned flow if asked)."""
    from hybrid_vo.odometry.config import PipelineConfig

    over = {"depth.weights": str((out / "weights" / "depth.pt").resolve()),
            "lvo.weights": str((out / "weights" / "lvo_3d.pt").resolve()), "flow.name": opt.flow}
    if opt.flow == "learned" and (out / "weights" / "flow.pt").is_file():
        over["flow.weights"] = str((out / "weights" / "flow.pt").resolve())
    over.update(flat_overrides(opt.recipe.get("pipeline", {})))
    return load_config(PipelineConfig, None, over)
