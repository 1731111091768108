"""Procedural KITTI-like driving worlds rendered with Open3D ray casting."""
