"""gentlegrasp_fge plugin package."""
