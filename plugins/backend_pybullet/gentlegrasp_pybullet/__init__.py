"""gentlegrasp_pybullet plugin package."""
