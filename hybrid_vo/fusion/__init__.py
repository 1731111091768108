"""Pose-graph fusion of odometry streams on GTSAM."""
