"""Evaluation (``hybrid-vo eval``, ``report``, ``calibrate``, ``tune``): the KITTI odometry metric, trajectory,
depth and map metrics, the benchmarks on real and synthetic data, the reports of L-VO and the baselines, plots."""
