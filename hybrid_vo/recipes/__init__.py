"""Training recipes shipped with the package: the YAML configs that produced the shipped
weights: ``hybrid-vo train depth|flow|lvo --recipe NAME`` (depth and flow: ``--time-limit MIN``
and ``--ship``, which writes the run's last checkpoint over the shipped weights file).

- ``depth_kitti_320x96.yaml``: hybrid_vo/weights/depth_kitti_320x96.pt (DepthTrainConfig)
- ``depth_kitti_320x96_stage2.yaml``: a fine-tuning stage after it, measured and not shipped
  (docs/decisions.md, "A second depth stage")
- ``flow_synth_320x96.yaml``: hybrid_vo/weights/flow_synth_320x96.pt (FlowTrainConfig)
- ``flow_traj_320x96.yaml``: the learned flow for the hard cases (frame skips, moving cars, worlds
  along the training trajectories); not shipped (the flow model card)
- ``lvo_scale_320x96.yaml``: L-VO at scale, 50 synthetic worlds (LVOTrainConfig;
  ``hybrid-vo train lvo --recipe lvo_scale_320x96`` or ``tools/train_lvo scale``, docs/lvo.md's history); its weights are not shipped (see there)
"""
from __future__ import annotations

from pathlib import Path

from hybrid_vo.errors import InputError

RECIPES_DIR = Path(__file__).resolve().parent


def recipe_names() -> list[str]:
    """The shipped recipes' names (file stems), sorted."""
    return sorted(p.stem for p in RECIPES_DIR.glob("*.yaml"))


def recipe_path(name: str) -> Path:
    """Path of the shipped recipe ``name`` (with or without .yaml)."""
    p = RECIPES_DIR / (name if name.endswith(".yaml") else f"{name}.yaml")
    if not p.is_file():
        raise InputError(f"no shipped recipe {name!r}; there are {', '.join(recipe_names())}")
    return p
