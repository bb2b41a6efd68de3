"""Internals of ``gentlegrasp view``: gripper geometry, colour maps, camera framing, the folder
adapters (run / collection / demo / detect) and the viser scene. The public entry points are in
:mod:`gentlegrasp.viewer`."""
