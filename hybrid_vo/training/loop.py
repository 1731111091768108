"""A small generic training loop: epochs of optimiser steps, progress bar, loss logs,
validation, periodic + resumable checkpoints, DDP-aware (rank 0 logs and writes).

The caller supplies the model-specific part as ``step_fn(model, batch) -> (loss, logs)``
where ``loss`` is a scalar tensor and ``logs`` a dict of floats, and optionally
``val_fn(model) -> dict`` of floats (run on rank 0 on the unwrapped model, no grad).

Files written in ``out_dir``:
    last.pt        checkpoint after each ``ckpt_every`` epochs, every ``ckpt_every_steps``
                   optimiser steps inside an epoch (where the resumed run goes on inside that
                   epoch, skipping its batches done) and at the end (for --resume)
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


def write_text_atomic(path: str | Path, text: str) -> None:
    """``text`` written to ``path`` through a temporary file and a rename (never half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(path: str | Path, obj: Any, indent: int = 2, default: Callable | None = None) -> None:
    """``obj`` as JSON (``indent``; ``default``: json.dumps' converter of other objects), atomically."""
    write_text_atomic(path, json.dumps(obj, indent=indent, default=default))


@dataclass
class FitResult:
    epochs_done: int
    steps_done: int
    history: list[dict] = field(default_factory=list)
    stopped_by_time: bool = False
    wall_s: float = 0.0


@dataclass
class _FitState:
    """What a checkpoint carries on between runs: the first epoch of this run, optimiser steps
    done, one history entry per epoch, the best validation value so far, the wall seconds of
    earlier runs; t0 is time.monotonic() when this run's training started."""

    start_epoch: int = 0
    step: int = 0
    history: list = field(default_factory=list)
    best: float = math.inf
    wall_before: float = 0.0
    t0: float = 0.0
    # inside start_epoch: {"batches": done, "sums": their step-log sums} (a mid-epoch checkpoint)
    partial: dict | None = None

    def wall_s(self) -> float:
        """Wall seconds of training, earlier runs included."""
        return self.wall_before + time.monotonic() - self.t0

    def extra(self, scheduler, partial: dict | None = None) -> dict:
        """The checkpoint's ``extra`` dict (read back by :func:`_resume_state`); ``partial``:
        the batches done in the epoch after the checkpoint's, and their log sums."""
        return {"step": self.step, "history": self.history, "best": self.best, "wall_s": self.wall_s(),
                "scheduler": scheduler.state_dict() if scheduler is not None else None,
                "partial": partial}


def _resume_state(out: Path, arch: dict, model, optimizer, scheduler) -> _FitState:
    """Load ``out/last.pt`` into model, optimizer and scheduler and return the state to go on
    from (InputError when there is none, or it is of another architecture)."""
    last = latest_checkpoint(out)
    if last is None:
        raise InputError("--resume: no last.pt to resume from", out)
    ck = load_checkpoint(last, expected_arch=arch, model=model, optimizer=optimizer)
    extra = ck.get("extra", {})
    if scheduler is not None and extra.get("scheduler") is not None:
        scheduler.load_state_dict(extra["scheduler"])
    return _FitState(start_epoch=int(ck["epoch"]) + 1, step=int(extra.get("step", 0)),
                     history=list(extra.get("history", [])), best=float(extra.get("best", math.inf)),
                     wall_before=float(extra.get("wall_s", 0.0)), partial=extra.get("partial"))


def _skip_batches(loader, n: int):
    """The loader's batches of this epoch from the n-th on: the sampler skips them where it
    can (:class:`~hybrid_vo.training.distributed.EpochSampler`), else they are drawn and
    dropped."""
    import itertools

    if n <= 0:
        return loader
    sampler = getattr(loader, "sampler", None)
    if hasattr(sampler, "skip") and getattr(loader, "batch_size", None):
        sampler.skip(n * loader.batch_size)
        return loader
    return itertools.islice(loader, n, None)


def fit(model, optimizer, train_loader, step_fn: Callable, *, epochs: int, out_dir: str | Path,
        arch: dict, config: Any = None, ctx: DistContext | None = None,
        val_fn: Callable | None = None, val_key: str = "loss", scheduler=None, resume: bool = False,
        ckpt_every: int = 1, log_every: int = 10, max_steps: int | None = None,
        time_limit_s: float | None = None, grad_clip: float | None = None,
        desc: str = "train", progress: bool = True, ckpt_every_steps: int | None = None) -> FitResult:
    """Train ``model`` for ``epochs`` epochs (or until ``max_steps`` / ``time_limit_s``).

    resume=True continues from ``out_dir/last.pt`` (model, optimiser, scheduler, epoch, step;
    inside the epoch where a ``ckpt_every_steps`` checkpoint was written, with the batches it
    had done skipped); a checkpoint of another architecture is refused (InputError). A
    non-finite loss stops training with InputError rather than writing NaN weights.
    """
    from tqdm import tqdm

    ctx = ctx or DistContext()
    out = Path(out_dir)
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
    state = _resume_state(out, arch, model, optimizer, scheduler) if resume else _FitState()
    log = LossLog(out / "losses.csv") if ctx.is_main else None
    state.t0 = time.monotonic()
    stopped_by_time = False
    epoch = state.start_epoch - 1
    for epoch in range(state.start_epoch, epochs):
        model.train()
        set_epoch(train_loader, epoch)
        part = state.partial if epoch == state.start_epoch else None
        state.partial = None
        done_before = int(part["batches"]) if part else 0
        total = len(train_loader) if hasattr(train_loader, "__len__") else None
        bar = tqdm(_skip_batches(train_loader, done_before), desc=f"{desc} {epoch + 1}/{epochs}",
                   leave=False, initial=done_before, total=total, disable=not (progress and ctx.is_main),
                   dynamic_ncols=True)
        ckpt = (_mid_epoch_checkpointer(out, model, optimizer, epoch, config, arch, state, scheduler)
                if ckpt_every_steps and ctx.is_main else None)
        sums, n, stopped_by_time = _train_epoch(bar, model, optimizer, step_fn, state, epoch, ctx, log, out,
                                                grad_clip, log_every, max_steps, time_limit_s,
                                                sums=dict(part["sums"]) if part else None, n=done_before,
                                                ckpt=ckpt, ckpt_every_steps=ckpt_every_steps)
        if stopped_by_time and total is not None and n < total:
            # stopped inside the epoch: a mid-epoch checkpoint, so a resumed run finishes it
            if ctx.is_main:
                _mid_epoch_checkpointer(out, model, optimizer, epoch, config, arch, state, scheduler)(n, dict(sums))
            barrier(ctx)
            return FitResult(epochs_done=epoch, steps_done=state.step, history=state.history,
                             stopped_by_time=True, wall_s=state.wall_s())
        if scheduler is not None:
            scheduler.step()
        entry = _epoch_entry(epoch, state, sums, n, ctx, model, val_fn)
        state.history.append(entry)
        done = (max_steps is not None and state.step >= max_steps) or stopped_by_time or epoch == epochs - 1
        if ctx.is_main:
            _save_epoch(out, model, optimizer, epoch, config, arch, state, scheduler, entry[f"val_{val_key}"]
                        if f"val_{val_key}" in entry else None, (epoch + 1) % max(1, ckpt_every) == 0 or done)
        barrier(ctx)
        if done:
            break
    return FitResult(epochs_done=epoch + 1, steps_done=state.step, history=state.history,
                     stopped_by_time=stopped_by_time, wall_s=state.wall_s())


def _mid_epoch_checkpointer(out: Path, model, optimizer, epoch: int, config, arch: dict, state: _FitState,
                            scheduler) -> Callable:
    """ckpt(batches done, their loss sums): last.pt inside epoch ``epoch`` (saved as the end of the
    epoch before, with the batches to skip on a resume)."""
    def ckpt(n_done, sums_done):
        save_checkpoint(out / "last.pt", model, optimizer, epoch - 1, config, arch,
                        state.extra(scheduler, {"batches": n_done, "sums": sums_done}))
    return ckpt


def _save_epoch(out: Path, model, optimizer, epoch: int, config, arch: dict, state: _FitState, scheduler,
                val: float | None, last: bool) -> None:
    """An epoch's end on the main process: best.pt when the validation figure ``val`` improved,
    last.pt when ``last``, and history.json."""
    if val is not None and val < state.best:
        state.best = val
        save_checkpoint(out / "best.pt", model, optimizer, epoch, config, arch, state.extra(scheduler))
    if last:
        save_checkpoint(out / "last.pt", model, optimizer, epoch, config, arch, state.extra(scheduler))
    write_json_atomic(out / "history.json", state.history)


def _train_epoch(bar, model, optimizer, step_fn: Callable, state: _FitState, epoch: int, ctx: DistContext,
                 log: LossLog | None, out: Path, grad_clip: float | None, log_every: int,
                 max_steps: int | None, time_limit_s: float | None, sums: dict | None = None, n: int = 0,
                 ckpt: Callable | None = None, ckpt_every_steps: int | None = None) -> tuple[dict, int, bool]:
    """One epoch of optimiser steps over the batches of ``bar`` (state.step counts them; rank 0
    logs every ``log_every`` steps and the first). Stops early at max_steps or when this run
    is past time_limit_s (s). ``sums`` / ``n``: the logs and batches of this epoch done
    before a resume; ``ckpt(n, sums)`` writes a mid-epoch checkpoint every ``ckpt_every_steps``
    steps. Returns (sums of the step logs, batches, stopped by time)."""
    import torch

    sums = {} if sums is None else sums
    if max_steps is not None and state.step >= max_steps:
        return sums, n, False  # a run resumed at its step limit trains no further
    for batch in bar:
        loss, logs = step_fn(model, batch)
        if not torch.isfinite(loss):
            raise InputError(f"non-finite training loss at epoch {epoch}, step {state.step}", out)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if grad_clip:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        optimizer.step()
        state.step += 1
        n += 1
        row = {"loss": float(loss.detach()), **{k: float(v) for k, v in logs.items()}}
        for k, v in row.items():
            sums[k] = sums.get(k, 0.0) + v
        if ctx.is_main:
            bar.set_postfix(loss=f"{row['loss']:.4f}")
            if state.step % log_every == 0 or state.step == 1:
                log.write({"epoch": epoch, "step": state.step, **row})
        if max_steps is not None and state.step >= max_steps:
            break
        if time_limit_s is not None and time.monotonic() - state.t0 > time_limit_s:
            return sums, n, True
        if ckpt is not None and state.step % ckpt_every_steps == 0:
            ckpt(n, dict(sums))
    return sums, n, False


def _epoch_entry(epoch: int, state: _FitState, sums: dict, n: int, ctx: DistContext, model,
                 val_fn: Callable | None) -> dict:
    """The epoch's history entry: the mean training logs (over ranks), the validation metrics
    of val_fn on rank 0 (unwrapped model, eval mode, no grad) and the wall seconds so far."""
    import torch

    entry = {"epoch": epoch, "step": state.step,
             **{f"train_{k}": all_reduce_mean(v / max(n, 1), ctx) for k, v in sums.items()}}
    if val_fn is not None and ctx.is_main:
        m = unwrap(model)
        m.eval()
        with torch.no_grad():
            metrics = val_fn(m)
        m.train()
        entry.update({f"val_{k}": float(v) for k, v in metrics.items()})
    entry["wall_s"] = state.wall_s()
    return entry
