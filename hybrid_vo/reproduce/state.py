"""OUT/state.json: the finished stages of a reproduce run with their seconds, written
atomically after every change, so an interrupted run resumes without losing finished work."""
from __future__ import annotations

import json
import time
from contextlib import contextmanager
from pathlib import Path

from hybrid_vo.errors import InputError
from hybrid_vo.io.atomic import write_json_atomic

STATE_VERSION = 1


class RunState:
    """{"version", "args", "stages": {name: {"done", "seconds", "result"}}} in ``path``.

    A stage interrupted (KeyboardInterrupt or an error) keeps its seconds so far as
    ``partial_seconds``; the seconds of a resumed stage add up over its attempts."""

    def __init__(self, path: Path, args: dict, resume: bool):
        self.path = Path(path)
        if self.path.is_file():
            try:
                data = json.loads(self.path.read_text())
            except (OSError, ValueError) as exc:
                raise InputError(f"unreadable state file ({exc})", self.path) from None
            if not resume:
                raise InputError("this folder holds a reproduce run: add --resume to continue it, "
                                 "or choose another --out", self.path.parent)
            if data.get("args") != args:
                diff = sorted(k for k in set(args) | set(data.get("args", {}))
                              if args.get(k) != data.get("args", {}).get(k))
                raise InputError(f"--resume with other options than the run in this folder "
                                 f"({', '.join(diff)} differ)", self.path)
            self.data = data
        else:
            self.data = {"version": STATE_VERSION, "args": args, "stages": {}}
            self.save()

    def save(self) -> None:
        write_json_atomic(self.path, self.data)

    def done(self, stage: str) -> bool:
        return bool(self.data["stages"].get(stage, {}).get("done"))

    def result(self, stage: str) -> dict:
        return self.data["stages"].get(stage, {}).get("result", {})

    def seconds(self) -> dict:
        return {k: float(v.get("seconds", v.get("partial_seconds", 0.0)))
                for k, v in self.data["stages"].items()}

    @contextmanager
    def stage(self, name: str):
        """Time a stage; on success the caller's ``box["result"]`` is stored with done=True."""
        entry = self.data["stages"].setdefault(name, {})
        before = float(entry.get("partial_seconds", 0.0))
        t0 = time.monotonic()
        box: dict = {"result": {}}
        try:
            yield box
        except BaseException:
            entry["partial_seconds"] = before + time.monotonic() - t0
            entry["done"] = False
            self.save()
            raise
        entry.update(done=True, seconds=before + time.monotonic() - t0, result=box["result"])
        entry.pop("partial_seconds", None)
        self.save()
