"""Learned front end: optical flow and monocular depth."""
