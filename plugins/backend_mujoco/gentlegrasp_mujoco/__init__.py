"""gentlegrasp_mujoco plugin package."""
