"""Pose-graph fusion of odometry streams on GTSAM (see :mod:`hybrid_vo.fusion.pose_graph`)."""
from hybrid_vo.fusion.bias import align_to_reference
from hybrid_vo.fusion.nees import mean_nees, nees, relative_pose_error
from hybrid_vo.fusion.pose_graph import PoseGraph, cov_first_to_local, cov_local_to_first

__all__ = ["PoseGraph", "align_to_reference", "cov_first_to_local", "cov_local_to_first", "nees", "mean_nees",
           "relative_pose_error"]
