"""Pipeline presets shipped with the package: YAML files of :class:`~hybrid_vo.odometry.config.
PipelineConfig` values that trade speed against accuracy (``hybrid-vo compare --preset fast``).
A ``--config`` file and dotted overrides go on top of the preset; a run's OUT/config.yaml holds
the merged result.

- ``fast``: PnP and the road stream only (no L-VO, no skip factors, no patch-warp polish of
  the flow targets): for real time on a small CPU.
- ``default``: the defaults, the README's tables.
- ``accurate``: the default's streams with a second skip stride and DIS at its medium preset:
  for offline runs.

Their measured frame rates and errors, with the commands: the README's results table (docs/results.md in full) and
docs/speed.md.
"""
from __future__ import annotations

from pathlib import Path

from hybrid_vo.errors import InputError

PRESETS_DIR = Path(__file__).resolve().parent
PRESETS = ("fast", "default", "accurate")


def preset_path(name: str) -> Path:
    """The YAML file of preset ``name`` (one of :data:`PRESETS`)."""
    if name not in PRESETS:
        raise InputError(f"--preset must be one of {', '.join(PRESETS)}, got {name!r}")
    return PRESETS_DIR / f"{name}.yaml"


__all__ = ["PRESETS", "PRESETS_DIR", "preset_path"]
