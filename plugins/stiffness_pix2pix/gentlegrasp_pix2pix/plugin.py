"""Entry point of gentlegrasp_pix2pix: hook implementations (registers nothing yet)."""
