"""Entry point of gentlegrasp_fge: hook implementations (registers nothing yet)."""
