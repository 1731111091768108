"""Classical reference methods the learned odometry is compared against.

- :mod:`baselines.mono_fixed_height`: monocular VO in the style of VISO2-M (five-point essential
  matrix in RANSAC, metric scale from a ground plane seen at a known camera height and pitch).
- :mod:`baselines.stereo_pnp`: stereo reference in the style of VISO2-S (SGBM depth of the
  rectified pair, features tracked to the next left frame, PnP in RANSAC), an upper bound.

Both take a :class:`hybrid_vo.datasets.base.Sequence` and return ``(poses, info)``: poses
(N, 4, 4) T_world_cam with ``poses[0] = I`` and a dict of per-frame diagnostics.
"""
from __future__ import annotations

__all__ = ["run_mono_fixed_height", "run_stereo_pnp"]


def __getattr__(name):  # lazy, so `import baselines` stays light
    if name == "run_mono_fixed_height":
        from baselines.mono_fixed_height import run_mono_fixed_height

        return run_mono_fixed_height
    if name == "run_stereo_pnp":
        from baselines.stereo_pnp import run_stereo_pnp

        return run_stereo_pnp
    raise AttributeError(name)
