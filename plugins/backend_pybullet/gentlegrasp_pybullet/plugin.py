"""Entry point of gentlegrasp_pybullet: hook implementations (registers nothing yet)."""
