"""Classical baselines: fixed-camera-height monocular VO (VISO2-M style), stereo PnP."""
