"""Deterministic seeding of Python, NumPy and torch (and DataLoader workers)."""
from __future__ import annotations

import os
import random

import numpy as np


def seed_everything(seed: int, deterministic: bool = True) -> None:
    """Seed every generator; with ``deterministic`` ask torch for deterministic kernels."""
    import torch

    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)
    os.environ.setdefault("PYTHONHASHSEED", str(seed))
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
        if hasattr(torch.backends, "cudnn"):
            torch.backends.cudnn.benchmark = False
            torch.backends.cudnn.deterministic = True


def worker_init_fn(worker_id: int) -> None:
    """DataLoader worker seeding: derive NumPy/random seeds from torch's per-worker seed."""
    import torch

    s = torch.initial_seed() % (2 ** 32)
    np.random.seed(s)
    random.seed(s)


def make_generator(seed: int):
    """A seeded torch.Generator for DataLoader shuffling."""
    import torch

    g = torch.Generator()
    g.manual_seed(seed)
    return g
