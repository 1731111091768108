"""Dense 3D mapping from (learned) depth and a trajectory (paper sections 3.6 and 4.4).

- :mod:`.points`: depth filtering (range, depth edges / border blur, invalid rims, confidence,
  stride) and back-projection with the full intrinsics into the world frame.
- :mod:`.occupancy`: probabilistic occupancy fusion with OctoMap (``pyoctomap``): log-odds beam
  model with free space along each ray, clamping, occupancy threshold.
  Sliding window: octree tiles no ray can reach are finalised into a leaf table and reloaded
  exactly on a revisit (bounded live tree).
- :mod:`.octree_stream`: OctoMap ``.ot`` streams decoded to leaf arrays, encoded back and cut
  into subtrees with numpy (extraction without a per-leaf loop; the window's cuts).
- :mod:`.tsdf`: Open3D VoxelBlockGrid TSDF fusion, marching-cubes surface, statistical outlier
  removal; sliding window (far blocks' surface kept, blocks freed).
- :mod:`.map_builder`: the per-frame loop feeding both, with per-frame time and memory.
- :mod:`.poses`: the camera poses a map is built along (ground truth, the fused odometry or a
  KITTI pose file).
- :mod:`.build`: one sequence's map built and written to a folder (what ``hybrid-vo map`` runs:
  poses, depth source, fusion, the output files).
- :mod:`.metrics`: accuracy / completeness against reference surface samples.
- :mod:`.preview`: bird's-eye and perspective preview PNGs (numpy z-buffer splatting).
- :mod:`.io`: .bt / .ot octree files and PLY point clouds / meshes (atomic writes).

The command is ``hybrid-vo map`` (:mod:`hybrid_vo.cli.map`).
"""
