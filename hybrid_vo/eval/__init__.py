"""Evaluation: KITTI odometry metric, trajectory metrics, depth metrics, plots."""
