"""Where the development data lives: the real KITTI clips a checkout's tests, recipes and
tools use when no root is given. ``$HYBRID_VO_SHARED_DATA``, else ``shared/data`` beside the
checkout (the development layout); a user passes ``--root`` instead. And where the project's
caches live (rendered worlds, L-VO pair caches, ONNX exports): :func:`cache_dir`."""
from __future__ import annotations

import os
from pathlib import Path

ENV_SHARED = "HYBRID_VO_SHARED_DATA"
ENV_CACHE = "HYBRID_VO_CACHE"


def shared_data_dir() -> Path:
    """The shared data folder (holding ``kitti/`` and ``kitti_raw/``); it may not exist."""
    env = os.environ.get(ENV_SHARED, "").strip()
    return Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "data"


def cache_dir(name: str) -> Path:
    """The cache folder ``name``: ``$HYBRID_VO_CACHE/name``, else ``~/.cache/hybrid-vo/name``;
    it may not exist."""
    base = os.environ.get(ENV_CACHE, "").strip()
    return (Path(base) if base else Path.home() / ".cache" / "hybrid-vo") / name
