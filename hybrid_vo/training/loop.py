"""A small generic training loop: epochs of optimiser steps, progress bar, loss logs,
validation, periodic + resumable checkpoints, DDP-aware (rank 0 logs and writes).

The caller supplies the model-specific part as ``step_fn(model, batch) -> (loss, logs)``
where ``loss`` is a scalar tensor and ``logs`` a dict of floats, and optionally
``val_fn(model) -> dict`` of floats (run on rank 0 on the unwrapped model, no grad).

Files written in ``out_dir``:
    last.pt        checkpoint after each ``ckpt_every`` epochs and at the end (for --resume)
    best.pt        checkpoint with the lowest ``val_key`` so far (when val_fn is given)
    losses.csv     one row per ``log_every`` steps: epoch, step, loss and step_fn's logs
    history.json   one entry per epoch: mean training logs, validation metrics, wall time
"""
from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from hybrid_vo.errors import InputError
from hybrid_vo.training.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint, unwrap
from hybrid_vo.training.distributed import DistContext, all_reduce_mean, barrier, set_epoch


class LossLog:
    """Append-only CSV of scalar logs; the header is fixed by the first row written."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fields: list[str] | None = None
        if self.path.is_file() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as fh:
                self._fields = next(csv.reader(fh), None)

    def write(self, row: dict[str, Any]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = self._fields is None
        if new:
            self._fields = list(row)
        with open(self.path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self._fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in self._fields})


def write_json_atomic(path: str | Path, obj: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)


@dataclass
class FitResult:
    epochs_done: int
    steps_done: int
    history: list[dict] = field(default_factory=list)
    stopped_by_time: bool = False
    wall_s: float = 0.0


def fit(model, optimizer, train_loader, step_fn: Callable, *, epochs: int, out_dir: str | Path,
        arch: dict, config: Any = None, ctx: DistContext | None = None,
        val_fn: Callable | None = None, val_key: str = "loss", scheduler=None, resume: bool = False,
        ckpt_every: int = 1, log_every: int = 10, max_steps: int | None = None,
        time_limit_s: float | None = None, grad_clip: float | None = None,
        desc: str = "train", progress: bool = True) -> FitResult:
    """Train ``model`` for ``epochs`` epochs (or until ``max_steps`` / ``time_limit_s``).

    resume=True continues from ``out_dir/last.pt`` (model, optimiser, scheduler, epoch, step);
    a checkpoint of another architecture is refused (InputError). A non-finite loss stops
    training with InputError rather than writing NaN weights.
    """
    import torch
    from tqdm import tqdm

    ctx = ctx or DistContext()
    out = Path(out_dir)
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
    start_epoch, step, history, best = 0, 0, [], math.inf
    wall_before = 0.0
    if resume:
        last = latest_checkpoint(out)
        if last is None:
            raise InputError("--resume: no last.pt to resume from", out)
        ck = load_checkpoint(last, expected_arch=arch, model=model, optimizer=optimizer)
        extra = ck.get("extra", {})
        start_epoch = int(ck["epoch"]) + 1
        step = int(extra.get("step", 0))
        history = list(extra.get("history", []))
        best = float(extra.get("best", math.inf))
        wall_before = float(extra.get("wall_s", 0.0))
        if scheduler is not None and extra.get("scheduler") is not None:
            scheduler.load_state_dict(extra["scheduler"])
    log = LossLog(out / "losses.csv") if ctx.is_main else None
    t0 = time.monotonic()
    stopped_by_time = False

    def extra_state():
        return {"step": step, "history": history, "best": best,
                "wall_s": wall_before + time.monotonic() - t0,
                "scheduler": scheduler.state_dict() if scheduler is not None else None}

    epoch = start_epoch - 1
    for epoch in range(start_epoch, epochs):
        model.train()
        set_epoch(train_loader, epoch)
        sums: dict[str, float] = {}
        n = 0
        bar = tqdm(train_loader, desc=f"{desc} {epoch + 1}/{epochs}", leave=False,
                   disable=not (progress and ctx.is_main), dynamic_ncols=True)
        for batch in bar:
            loss, logs = step_fn(model, batch)
            if not torch.isfinite(loss):
                raise InputError(f"non-finite training loss at epoch {epoch}, step {step}", out)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
            optimizer.step()
            step += 1
            n += 1
            row = {"loss": float(loss.detach()), **{k: float(v) for k, v in logs.items()}}
            for k, v in row.items():
                sums[k] = sums.get(k, 0.0) + v
            if ctx.is_main:
                bar.set_postfix(loss=f"{row['loss']:.4f}")
                if step % log_every == 0 or step == 1:
                    log.write({"epoch": epoch, "step": step, **row})
            if max_steps is not None and step >= max_steps:
                break
            if time_limit_s is not None and time.monotonic() - t0 > time_limit_s:
                stopped_by_time = True
                break
        if scheduler is not None:
            scheduler.step()
        entry = {"epoch": epoch, "step": step,
                 **{f"train_{k}": all_reduce_mean(v / max(n, 1), ctx) for k, v in sums.items()}}
        if val_fn is not None and ctx.is_main:
            m = unwrap(model)
            m.eval()
            with torch.no_grad():
                metrics = val_fn(m)
            m.train()
            entry.update({f"val_{k}": float(v) for k, v in metrics.items()})
        entry["wall_s"] = wall_before + time.monotonic() - t0
        history.append(entry)
        done = (max_steps is not None and step >= max_steps) or stopped_by_time or epoch == epochs - 1
        if ctx.is_main:
            vk = f"val_{val_key}"
            if vk in entry and entry[vk] < best:
                best = entry[vk]
                save_checkpoint(out / "best.pt", model, optimizer, epoch, config, arch, extra_state())
            if (epoch + 1) % max(1, ckpt_every) == 0 or done:
                save_checkpoint(out / "last.pt", model, optimizer, epoch, config, arch, extra_state())
            write_json_atomic(out / "history.json", history)
        barrier(ctx)
        if done:
            break
    return FitResult(epochs_done=epoch + 1, steps_done=step, history=history,
                     stopped_by_time=stopped_by_time, wall_s=wall_before + time.monotonic() - t0)
