"""Training loop, checkpoints and distributed helpers shared by all networks.

- :mod:`.checkpoint`: :func:`save_checkpoint` / :func:`load_checkpoint` (atomic writes;
  architecture + config recorded; a checkpoint of another architecture or size is refused
  with an InputError naming the file).
- :mod:`.seeding`: :func:`seed_everything`, DataLoader worker seeding.
- :mod:`.distributed`: :func:`init_distributed` from torchrun's environment (gloo on CPU,
  nccl on GPU), DDP wrapping, DistributedSampler loaders, rank-0-only side effects.
- :mod:`.loop`: :func:`fit`, a generic epoch loop with tqdm, CSV/JSON loss logs, validation,
  periodic and best checkpoints and --resume.

Typical use (see hybrid_vo/frontend/depth_train.py)::

    ctx = init_distributed()
    seed_everything(cfg.seed + ctx.rank)
    model = wrap_model(Net(**arch), ctx)
    loader = make_loader(dataset, cfg.batch_size, ctx, seed=cfg.seed)
    fit(model, opt, loader, step_fn, epochs=cfg.epochs, out_dir=out, arch=arch, config=cfg,
        ctx=ctx, val_fn=val_fn, resume=resume)
"""
from hybrid_vo.training.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint, unwrap
from hybrid_vo.training.distributed import (DistContext, all_reduce_mean, barrier, cleanup_distributed,
                                            init_distributed, make_loader, set_epoch, wrap_model)
from hybrid_vo.training.loop import FitResult, LossLog, fit
from hybrid_vo.training.seeding import make_generator, seed_everything, worker_init_fn

__all__ = [
    "save_checkpoint", "load_checkpoint", "read_checkpoint", "unwrap",
    "DistContext", "init_distributed", "cleanup_distributed", "wrap_model", "make_loader",
    "set_epoch", "all_reduce_mean", "barrier",
    "fit", "FitResult", "LossLog",
    "seed_everything", "worker_init_fn", "make_generator",
]
