"""gentlegrasp_pix2pix plugin package."""
