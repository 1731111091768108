"""Atomic writes: a file is written beside its destination and renamed over it, so an
interrupted run leaves the old file or the new one, never half of one."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable

from hybrid_vo.errors import InputError


def atomic_tmp_path(path: str | os.PathLike) -> Path:
    """The temporary file to write before renaming it to ``path``: hidden, in the same folder (one
    file system), per process, keeping the suffix (writers such as cv2.imwrite choose the format by it)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")


def write_atomic(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` writes the file to a temporary path, then it is renamed to ``path`` (its
    folder created first); a ``write`` that returns False (as cv2.imwrite does) is an error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_tmp_path(path)
    if write(tmp) is False:
        tmp.unlink(missing_ok=True)
        raise InputError("could not write the file", path)
    os.replace(tmp, path)
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path``, creating its folder."""
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int = 2,
                      default: Callable[[Any], Any] | None = None) -> None:
    """Write ``obj`` as JSON to ``path`` (``indent``; ``default``: json.dumps' converter of other
    objects), creating its folder."""
    write_text_atomic(path, json.dumps(obj, indent=indent, default=default))


def write_figure_atomic(fig, path: str | os.PathLike, **savefig_kw) -> Path:
    """Save a matplotlib figure to ``path`` (its suffix picks the format), creating its folder."""
    return write_atomic(path, lambda tmp: fig.savefig(tmp, **savefig_kw))
