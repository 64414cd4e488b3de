"""Geometry, metrics, the stereo rig and random streams: numpy only, no other layer."""
