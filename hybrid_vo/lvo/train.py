"""Training recipe of L-VO (paper Sec. 4.2): typed config, cached data, augmentation, fit,
calibration of the covariance on validation residuals.

Full recipe (config defaults): Adam (0.9, 0.999), lr 1e-4 decayed by 0.95 per epoch, batch
100, 100 epochs, 320x96 inputs, L2 on the weights as Adam's (coupled) ``weight_decay`` (the
paper's lambda3 ||W||^2 has gradient 2 lambda3 W, i.e. weight_decay = 2 lambda3).

Augmentation, on cached flow + inverse depth (the images are gone by then):
* geometric: a horizontal mirror about the principal point column (u -> 2 cx - u, flow
  u -> -u) with mirrored labels (x -> -x, e_z -> -e_z, e_y -> -e_y): the only one of the
  paper's geometric augmentations that keeps the labels exact. Image translation shifts the
  principal point, image rotation mixes y into x (and needs fx = fy), and scaling the flow
  changes translation- and rotation-induced flow differently; a consistent version of those
  would need re-rendering, so they are not applied.
* scene scale (``scene_scale``): the whole scene and its motion scaled by one factor per pair
  (depths and translation times k, flow and rotation unchanged), which is exact and makes the
  metric scale of the translation follow the depth input rather than a speed prior.
* photometric: colour/brightness/gamma act on the images before flow; with cached flow they
  are replaced by perturbing the cached inputs: Gaussian flow noise (px) and a smooth
  multiplicative inverse-depth error (per-pixel field + a per-pair global scale), which also
  stands in for the errors of a learned depth network when training on ground-truth depth.

Deviations needed for stable/cheap training, all in the config: the association layer is run
once per cached pair and augmentation is applied after it (:class:`AssociatedPairs`); the
output biases start at the training means; the sigma of the bivariate Gaussian has a 5 mm
floor, raised to 5 cm and lowered linearly over the first ``sigma_warmup_steps`` steps
(without it the NLL spikes to 1e3-1e4 when sigma collapses early); ``bf16`` autocasts the
convolution streams (AMX on this CPU, ~3x faster), the regressors stay float32.

Run: ``hybrid-vo train lvo [--config YAML] [--out DIR] [--resume]``, or multi-process
``torchrun --nproc_per_node=N .venv/bin/hybrid-vo train lvo ...`` (DDP, gloo on CPU).
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import pose_from_xyz_euler
from hybrid_vo.io.atomic import write_json_atomic
from hybrid_vo.lvo.augment import AssociatedPairs, augment_associated, forward_associated
from hybrid_vo.lvo.train_config import LVOTrainConfig, arch_from_config
from hybrid_vo.lvo.train_data import build_datasets, calibration_pairs
from hybrid_vo.training.checkpoint import latest_checkpoint, read_checkpoint, unwrap
from hybrid_vo.training.distributed import cleanup_distributed, init_distributed, make_loader, wrap_model
from hybrid_vo.training.loop import fit
from hybrid_vo.training.seeding import seed_everything

# -- steps -----------------------------------------------------------------------------

def forward_batch(model, batch: dict, device="cpu"):
    """Network outputs (trans (B, 6), rot_deg (B, 3)) for a batch of raw pairs."""
    from hybrid_vo.lvo.predictor import prepare_inputs

    arch = unwrap(model).arch
    flow_in, depth_in, _ = prepare_inputs(batch["flow"].to(device), batch["invd_k"].to(device),
                                          batch["invd_k1"].to(device), arch)
    if getattr(unwrap(model), "conv_bf16", False):
        import torch

        cl = torch.channels_last
        flow_in = flow_in.contiguous(memory_format=cl)
        depth_in = None if depth_in is None else depth_in.contiguous(memory_format=cl)
    return model(flow_in, depth_in)


def predict_dataset(model, ds, batch_size: int = 64, device="cpu"):
    """(trans (N, 6), euler_pred rad (N, 3), t_gt (N, 3), euler_gt (N, 3)) without augmentation."""
    import torch
    from torch.utils.data import DataLoader

    outs = {"trans": [], "rot": [], "t": [], "e": []}
    model.eval()
    with torch.no_grad():
        for b in DataLoader(ds, batch_size=batch_size, shuffle=False):
            tr, rot = (forward_associated if "x" in b else forward_batch)(model, b, device)
            outs["trans"].append(tr.double().cpu().numpy())
            outs["rot"].append(np.deg2rad(rot.double().cpu().numpy()))
            outs["t"].append(b["t"].double().numpy())
            outs["e"].append(b["euler"].double().numpy())
    return tuple(np.concatenate(outs[k]) for k in ("trans", "rot", "t", "e"))


def val_metrics(trans, rot, t_gt, e_gt, calib=None) -> dict:
    """Validation numbers: NLL, RMS errors, NEES (2-dof x/z; 6-dof with a calibration)."""
    import torch

    from hybrid_vo.lvo.bivariate import bivariate_nll, xz_nees

    nll = float(bivariate_nll(torch.from_numpy(trans), torch.from_numpy(t_gt[:, [0, 2]])).mean())
    m = {"nll": nll,
         "rmse_x": float(np.sqrt(np.mean((trans[:, 0] - t_gt[:, 0]) ** 2))),
         "rmse_z": float(np.sqrt(np.mean((trans[:, 1] - t_gt[:, 2]) ** 2))),
         "rmse_y": float(np.sqrt(np.mean((trans[:, 5] - t_gt[:, 1]) ** 2))),
         "rmse_rot_deg": float(np.rad2deg(np.sqrt(np.mean(np.sum((rot - e_gt) ** 2, 1))))),
         "nees_xz_uncal": float(np.mean(xz_nees(trans, t_gt[:, [0, 2]])))}
    if calib is not None:
        m.update(nees6(trans, rot, t_gt, e_gt, calib))
    return m


def nees6(trans, rot, t_gt, e_gt, calib) -> dict:
    """Mean 6-dof NEES (should be ~6) and 2-dof x/z NEES (~2) under ``calib``."""
    from hybrid_vo.lvo.bivariate import nees, pose_covariance, xz_nees

    t_pred = np.stack([trans[:, 0], trans[:, 5], trans[:, 1]], 1)
    T_est = pose_from_xyz_euler(t_pred, rot)
    T_gt = pose_from_xyz_euler(t_gt, e_gt)
    covs = np.stack([pose_covariance(trans[i], rot[i], T_est[i, :3, :3], calib) for i in range(len(trans))])
    n6 = nees(T_est, covs, T_gt)
    return {"nees6_mean": float(np.mean(n6)), "nees6_median": float(np.median(n6)),
            "nees_xz": float(np.mean(xz_nees(trans, t_gt[:, [0, 2]], calib.sxz_scale)))}


def sigma_floor(step: int, cfg: LVOTrainConfig) -> float | None:
    """log-sigma lower bound at ``step``: linear from log(sigma_warmup_start) to the
    permanent floor over ``sigma_warmup_steps`` steps (None afterwards)."""
    from hybrid_vo.lvo.bivariate import LOG_SIGMA_MIN

    if cfg.sigma_warmup_steps <= 0 or step >= cfg.sigma_warmup_steps:
        return None
    a = step / cfg.sigma_warmup_steps
    return (1 - a) * float(np.log(cfg.sigma_warmup_start)) + a * LOG_SIGMA_MIN


def init_output_biases(net, ds) -> None:
    """Start the regressors at the training means of z, y and the Euler angles (the last
    layers are initialised near zero, so the first predictions are these means)."""
    import torch

    labels = [(p.ps.t, p.ps.euler) if hasattr(p, "ps") else (p.t, p.euler) for p in ds.parts]
    t = np.concatenate([a[p.idx] for (a, _), p in zip(labels, ds.parts)]) if len(ds) else np.zeros((1, 3))
    e = np.concatenate([b[p.idx] for (_, b), p in zip(labels, ds.parts)]) if len(ds) else np.zeros((1, 3))
    with torch.no_grad():
        net.trans_head[-1].bias[1] = float(t[:, 2].mean())
        net.trans_head[-1].bias[5] = float(t[:, 1].mean())
        net.rot_head[-1].bias[:] = torch.from_numpy(np.rad2deg(e.mean(0))).float()


def train_lvo(cfg: LVOTrainConfig, out_dir: str | Path, resume: bool = False, log=print,
              ship_to: str | Path | None = None) -> dict:
    """Build data, train, calibrate; writes ``out_dir/lvo_<variant>.pt`` (+ last/best.pt,
    losses.csv, history.json, summary.json). Returns the summary dict (empty off rank 0)."""
    import torch

    from hybrid_vo.lvo.predictor import lvo_arch_dict

    out = Path(out_dir)
    torch.set_num_threads(max(1, int(cfg.threads)))
    ctx = init_distributed(cfg.device)
    seed_everything(cfg.seed + ctx.rank, deterministic=False)
    arch = arch_from_config(cfg)
    train_ds, val_ds, desc = build_datasets(cfg, log if ctx.is_main else (lambda *_: None))
    if len(train_ds) == 0:
        raise InputError("lvo: no training pairs (check the split and data sources)")
    W, H = arch.input_size
    first = train_ds[0]["x" if isinstance(train_ds, AssociatedPairs) else "flow"]
    if tuple(first.shape[-2:]) != (H, W):
        raise InputError(f"lvo: cached pairs are {first.shape[-1]}x{first.shape[-2]}, the network takes {W}x{H}")
    model = _build_model(cfg, arch, train_ds, resume, ctx, log)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas),
                           weight_decay=cfg.weight_decay)
    train_assoc = train_ds if isinstance(train_ds, AssociatedPairs) else \
        AssociatedPairs.from_dataset(train_ds, cfg.data.depth_input, progress=ctx.is_main)
    loader = make_loader(train_assoc, cfg.batch_size, ctx, shuffle=True, seed=cfg.seed)
    gamma = epoch_lr_factor(cfg, len(loader))
    resumed = _resumed_extra(out) if resume else {}   # the checkpoint is read once here
    _check_resumed_decay(resumed, gamma, out)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=gamma)
    step_fn, val_fn = _objective(cfg, val_ds, ctx, int(resumed.get("step", 0)))
    t0 = time.time()
    res = fit(model, opt, loader, step_fn, epochs=cfg.epochs, out_dir=out, arch=lvo_arch_dict(arch),
              config=dataclasses.asdict(cfg), ctx=ctx, val_fn=val_fn if len(val_ds) else None,
              val_key="loss", scheduler=sched, resume=resume, ckpt_every=cfg.ckpt_every,
              ckpt_every_steps=cfg.ckpt_every_steps or None,
              log_every=cfg.log_every,
              time_limit_s=cfg.time_limit_min * 60 if cfg.time_limit_min > 0 else None,
              max_steps=cfg.max_steps if cfg.max_steps > 0 else None,
              grad_clip=cfg.grad_clip or None, desc=f"lvo-{arch.variant}")
    summary = {}
    if ctx.is_main:
        summary = _calibrate_and_export(cfg, model, train_ds, val_ds, desc, res, t0,
                                        out, ship_to, ctx, log)
    cleanup_distributed()
    return summary


def epoch_lr_factor(cfg: LVOTrainConfig, steps_per_epoch: int) -> float:
    """The learning-rate factor applied after each epoch: ``cfg.lr_decay``, or with
    ``cfg.lr_decay_per_1k_steps`` > 0 that factor per 1 000 steps over an epoch of
    ``steps_per_epoch`` optimiser steps."""
    if cfg.lr_decay_per_1k_steps > 0:
        return float(cfg.lr_decay_per_1k_steps) ** (max(int(steps_per_epoch), 1) / 1000.0)
    return float(cfg.lr_decay)


def _check_resumed_decay(resumed: dict, gamma: float, out: Path) -> None:
    """A resumed run keeps the learning-rate factor its checkpoint was written with (the
    scheduler's state in ``resumed``, :func:`_resumed_extra`, holds it): refuse another one
    rather than ignore it."""
    saved = (resumed.get("scheduler") or {}).get("gamma")
    if saved is not None and not np.isclose(float(saved), gamma, rtol=1e-9, atol=0.0):
        raise InputError(f"the run was trained with a learning-rate factor of {float(saved):.6g} per epoch and "
                         f"this config asks for {gamma:.6g}; resume with the run's lr_decay / "
                         "lr_decay_per_1k_steps, or train into a new --out", Path(out) / "last.pt")


def _build_model(cfg: LVOTrainConfig, arch, train_ds, resume: bool, ctx, log):
    """The (DDP-wrapped) network: fine-tuned from ``cfg.init_weights``, else (not resuming)
    with the output biases at the training means; bf16 convolutions in channels_last."""
    import torch

    from hybrid_vo.lvo.network import LVONet

    net0 = LVONet(arch)
    if cfg.init_weights and not resume:
        from hybrid_vo.lvo.predictor import lvo_arch_dict
        from hybrid_vo.training.checkpoint import load_checkpoint

        load_checkpoint(cfg.init_weights, expected_arch=lvo_arch_dict(arch), model=net0)
        if ctx.is_main:
            log(f"lvo: fine-tuning from {cfg.init_weights}")
    elif not resume:
        init_output_biases(net0, train_ds)
    if cfg.bf16:
        net0.conv_bf16 = True
        net0 = net0.to(memory_format=torch.channels_last)
    return wrap_model(net0, ctx)


def _resumed_extra(out: Path) -> dict:
    """The ``extra`` record (optimiser step, scheduler state, ...) of the latest checkpoint in
    ``out``; {} when there is none."""
    last = latest_checkpoint(out)
    return {} if last is None else dict(read_checkpoint(last).get("extra") or {})


def _objective(cfg: LVOTrainConfig, val_ds, ctx, step: int):
    """(step_fn, val_fn) of :func:`hybrid_vo.training.loop.fit`: the augmented L-VO loss of an
    associated batch (the sigma floor follows the step count, from ``step``) and the
    validation numbers with their loss."""
    import torch

    from hybrid_vo.lvo.bivariate import LossWeights, lvo_loss

    weights = LossWeights(cfg.lambda_y, cfg.lambda_rot, 0.0)
    gen = torch.Generator().manual_seed(cfg.seed + 7919 * ctx.rank)
    counter = {"step": step}

    def step_fn(m, batch):
        b = augment_associated(batch, cfg.aug, gen)
        trans, rot = forward_associated(m, b, ctx.device)
        floor = sigma_floor(counter["step"], cfg)
        counter["step"] += 1
        t_gt = b["t"].to(ctx.device)
        loss, parts = lvo_loss(trans, rot, t_gt, b["euler"].to(ctx.device), weights,
                               log_sigma_min=floor)
        if cfg.lambda_mean > 0:
            l_mu = (trans[:, :2] - t_gt[:, [0, 2]]).square().sum(1).mean()
            loss = loss + cfg.lambda_mean * l_mu
            parts["l2_mean"] = l_mu.item()
        return loss, parts

    def val_fn(m):
        if len(val_ds) == 0:
            return {}
        mm = val_metrics(*predict_dataset(m, val_ds, device=ctx.device))
        lw = weights
        mm["loss"] = mm["nll"] + lw.lambda_y * mm["rmse_y"] ** 2 + lw.lambda_rot * mm["rmse_rot_deg"] ** 2
        return mm

    return step_fn, val_fn


def _calibrate_and_export(cfg: LVOTrainConfig, model, train_ds, val_ds, desc, res, t0: float,
                          out: Path, ship_to, ctx, log) -> dict:
    """Calibrate the covariance on the validation pairs (the training pairs without any),
    write ``out/lvo_<variant>.pt`` (and an int8 copy into ``ship_to``) and summary.json (its
    wall_s: seconds since ``t0``, the start of the fit); returns the summary."""
    import torch

    from hybrid_vo.lvo.predictor import save_lvo_checkpoint

    net = unwrap(model)
    arch = net.arch
    net.conv_bf16 = False
    net = net.to(memory_format=torch.contiguous_format)
    cal_ds, cal_what = calibration_pairs(cfg, val_ds, train_ds, log)
    _, cal, metrics = calibrate_on(net, cal_ds, cfg.calibration, ctx.device)
    summary = {"variant": arch.variant, "arch": arch.to_dict(), "epochs_done": res.epochs_done,
               "steps": res.steps_done, "stopped_by_time": res.stopped_by_time,
               "train_pairs": len(train_ds), "val_pairs": len(val_ds), "data": desc,
               "wall_s": time.time() - t0, "calibration": cal.to_dict(), "val": metrics,
               "calibrated_on": cal_what, "calibration_pairs": len(cal_ds),
               "config": dataclasses.asdict(cfg)}
    final = out / f"lvo_{arch.variant}.pt"
    save_lvo_checkpoint(final, net, cal, meta=summary, config=dataclasses.asdict(cfg),
                        epoch=res.epochs_done)
    if ship_to is not None:
        save_lvo_checkpoint(Path(ship_to) / f"lvo_{arch.variant}.pt", net, cal,
                            meta=summary, config=dataclasses.asdict(cfg), quantize="int8",
                            epoch=res.epochs_done)
    write_json_atomic(out / "summary.json", summary)
    log(f"lvo-{arch.variant}: {res.epochs_done} epochs, {res.steps_done} steps, "
        f"val NLL {metrics['nll']:.3f}, rmse x/z {metrics['rmse_x']:.3f}/{metrics['rmse_z']:.3f} m, "
        f"rot {metrics['rmse_rot_deg']:.3f} deg, NEES6 {metrics['nees6_mean']:.2f} -> {final}")
    return summary


def calibrate_on(net, ds, statistic: str, device="cpu"):
    """The covariance calibration of ``net`` on the pairs ``ds`` by ``statistic`` (mean or
    median) -> (predictions, Calibration, validation metrics under it)."""
    from hybrid_vo.lvo.bivariate import calibrate

    pred = predict_dataset(net, ds, device=device)
    cal = calibrate(*pred, statistic=statistic)
    return pred, cal, val_metrics(*pred, calib=cal)


def finished_run(out_dir: str | Path, variant: str) -> Path:
    """``out_dir/lvo_<variant>.pt`` of a finished training run (InputError when absent)."""
    src = Path(out_dir) / f"lvo_{variant}.pt"
    if not src.is_file():
        raise InputError("no finished L-VO run here (train it first)", src)
    return src


def ship_run(out_dir: str | Path, variant: str, ship_to: str | Path) -> Path:
    """Write the int8 copy of a finished run's ``out_dir/lvo_<variant>.pt`` into ``ship_to``
    (what ``--ship`` does at the end of a run), with its calibration, meta and config."""
    from hybrid_vo.lvo.predictor import load_lvo_checkpoint, save_lvo_checkpoint

    model, calib, ck = load_lvo_checkpoint(finished_run(out_dir, variant))
    dst = Path(ship_to) / f"lvo_{variant}.pt"
    save_lvo_checkpoint(dst, model, calib, meta=(ck.get("extra") or {}).get("meta"), config=ck.get("config"),
                        quantize="int8", epoch=int(ck.get("epoch", 0)))
    return dst


def recalibrate_run(cfg: LVOTrainConfig, out_dir: str | Path, log=print) -> dict:
    """Calibrate a finished run's ``out_dir/lvo_<variant>.pt`` again with ``cfg.calibration``
    on ``cfg``'s calibration worlds, or its validation pairs when it names none (the weights
    are not touched); rewrites the checkpoint and summary.json (atomically) and returns
    {"before": ..., "after": ...} calibrations with their NEES on those pairs."""
    from hybrid_vo.lvo.predictor import load_lvo_checkpoint, save_lvo_checkpoint

    out = Path(out_dir)
    src = finished_run(out, cfg.net.variant)
    model, old, ck = load_lvo_checkpoint(src)
    cal_ds, cal_what = calibration_pairs(cfg, log=log)
    if len(cal_ds) == 0:
        raise InputError("recalibrate: the config gives no pairs to calibrate on", src)
    pred, cal, metrics = calibrate_on(model, cal_ds, cfg.calibration, cfg.device)
    update = {"calibration": cal.to_dict(), "calibration_statistic": cfg.calibration, "val": metrics,
              "calibrated_on": cal_what, "calibration_pairs": len(cal_ds)}
    meta = dict((ck.get("extra") or {}).get("meta") or {})
    meta.update(update)
    save_lvo_checkpoint(src, model, cal, meta=meta, config=ck.get("config"), epoch=int(ck.get("epoch", 0)))
    if (out / "summary.json").is_file():
        summary = json.loads((out / "summary.json").read_text())
        summary.update(update)
        write_json_atomic(out / "summary.json", summary)
    before = {"calibration": old.to_dict(), **nees6(*pred, old)}
    log(f"lvo-{cfg.net.variant}: recalibrated ({cfg.calibration}) on {len(cal_ds)} {update['calibrated_on']}: "
        f"NEES6 mean / median {before['nees6_mean']:.2f} / {before['nees6_median']:.2f} -> "
        f"{metrics['nees6_mean']:.2f} / {metrics['nees6_median']:.2f} -> {src}")
    return {"before": before, "after": {"calibration": cal.to_dict(), **metrics}}


def dump_json(obj) -> str:
    return json.dumps(obj, indent=2)
