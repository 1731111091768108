"""Procedural KITTI-like driving worlds rendered with Open3D ray casting.

Modules (maths first, I/O at the edge):

- trajectory.py: generated KITTI-like camera-0 trajectories (10 Hz, 0-15 m/s, turns, stops),
  each the prefix of one 5000-frame drive per (id, seed).
- world.py: streets laid along a trajectory (road, kerbs, pavements, verges, terrain,
  buildings, poles, signs, trees, hedges, fences, parked and moving cars) as triangle meshes
  with per-surface texture coordinates.
- textures.py: filtered procedural textures, sun/sky lighting, sky.
- render.py: Embree ray casting (RaycastingScene): colour, z-depth, exact flow, moving mask.
- export.py: the KITTI odometry layout on disk (+ depth_2, depth_3, flow_2, mask_2,
  world.json), resume, refusal of another world, the cache used when no KITTI is found (one
  folder per world, frames rendered on demand; opened by
  hybrid_vo.datasets.factory.open_synthetic_sequence, the one opener of synthetic worlds).
- dataset.py: training/test sets, several seeds per sequence id, paper split.

Command line: ``hybrid-vo synth --seq 05 --out ROOT [--frames N] [--size WxH] [--seed S]
[--trajectory POSES.txt] [--moving-cars N]``; training sets: ``hybrid-vo synth --split train --seeds 0,1,2 --out DIR``.
"""
