"""Dense 3D mapping: OctoMap occupancy fusion and Open3D TSDF surfaces."""
