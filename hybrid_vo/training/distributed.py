"""DistributedDataParallel under ``torchrun`` (NCCL on GPUs, gloo on CPU), or a single process.

``torchrun --nproc_per_node=2 $(which hybrid-vo) train depth ...`` sets RANK, WORLD_SIZE,
LOCAL_RANK, MASTER_ADDR and MASTER_PORT; :func:`init_distributed` reads them. Without them
everything runs in one process and every helper is a no-op. Only rank 0 logs, writes
checkpoints and shows progress bars (:attr:`DistContext.is_main`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from hybrid_vo.training.seeding import make_generator, worker_init_fn


@dataclass(frozen=True)
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: str = "cpu"
    backend: str | None = None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def is_main_launch() -> bool:
    """Whether this process is rank 0 of a torchrun launch (or not under torchrun): the one that
    writes files, also after the process group is gone."""
    return int(os.environ.get("RANK", "0")) == 0


def init_distributed(device: str | None = None, backend: str | None = None) -> DistContext:
    """Initialise the process group from torchrun's environment variables (if present).

    device: "cpu", "cuda" or None (cuda when available). backend defaults to nccl on cuda
    and gloo on cpu.
    """
    import torch
    import torch.distributed as dist

    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext(device=device)
    rank = int(os.environ["RANK"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    if device.startswith("cuda"):
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    backend = backend or ("nccl" if device.startswith("cuda") else "gloo")
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistContext(rank=rank, world_size=world, local_rank=local, device=device, backend=backend)


def cleanup_distributed() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def wrap_model(model, ctx: DistContext):
    """Move to the context's device and wrap in DDP when distributed."""
    model = model.to(ctx.device)
    if not ctx.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel as DDP

    if ctx.device.startswith("cuda"):
        return DDP(model, device_ids=[ctx.local_rank])
    return DDP(model)


class EpochSampler:
    """Indices 0..n-1 in an order that is a function of (seed, epoch) alone (shuffled, or in
    order), so a resumed run sees each epoch in the order the uninterrupted run saw it.
    :meth:`skip` drops the first indices of the next pass (resuming inside an epoch)."""

    def __init__(self, n: int, seed: int = 0, shuffle: bool = True):
        self.n, self.seed, self.shuffle = int(n), int(seed), bool(shuffle)
        self.epoch = 0
        self._skip = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def skip(self, k: int) -> None:
        """The next pass starts at its k-th index."""
        self._skip = max(0, min(int(k), self.n))

    def __len__(self) -> int:
        return self.n - self._skip

    def __iter__(self):
        import torch

        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
            idx = torch.randperm(self.n, generator=g).tolist()
        else:
            idx = list(range(self.n))
        start, self._skip = self._skip, 0
        return iter(idx[start:])


def make_loader(dataset, batch_size: int, ctx: DistContext, shuffle: bool = True, seed: int = 0,
                num_workers: int = 0, drop_last: bool = True):
    """A DataLoader whose order per epoch depends on (seed, epoch) alone (call
    :func:`set_epoch`): an :class:`EpochSampler` in one process, a DistributedSampler under
    torchrun."""
    from torch.utils.data import DataLoader, DistributedSampler

    if ctx.distributed:
        sampler = DistributedSampler(dataset, num_replicas=ctx.world_size, rank=ctx.rank,
                                     shuffle=shuffle, seed=seed, drop_last=drop_last)
    else:
        sampler = EpochSampler(len(dataset), seed=seed, shuffle=shuffle)
    bs = max(1, min(batch_size, len(dataset) // max(1, ctx.world_size))) if drop_last else batch_size
    return DataLoader(dataset, batch_size=bs, sampler=sampler, num_workers=num_workers,
                      drop_last=drop_last, worker_init_fn=worker_init_fn, generator=make_generator(seed))


def set_epoch(loader, epoch: int) -> None:
    sampler = getattr(loader, "sampler", None)
    if hasattr(sampler, "set_epoch"):
        sampler.set_epoch(epoch)


def all_reduce_mean(value: float, ctx: DistContext) -> float:
    """Mean of a scalar over all ranks (identity in one process)."""
    if not ctx.distributed:
        return float(value)
    import torch
    import torch.distributed as dist

    t = torch.tensor([float(value)], dtype=torch.float64,
                     device=ctx.device if ctx.device.startswith("cuda") else "cpu")
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return float(t.item()) / ctx.world_size


def barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        import torch.distributed as dist

        dist.barrier()
