"""Entry point of gentlegrasp_mujoco: hook implementations (registers nothing yet)."""
