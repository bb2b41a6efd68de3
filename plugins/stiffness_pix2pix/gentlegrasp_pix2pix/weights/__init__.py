"""Shipped pix2stiffness weights (default.safetensors + default.json) live here."""
