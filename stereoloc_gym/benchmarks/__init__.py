"""Benchmarks of the environment's hot paths (``python -m stereoloc_gym.benchmarks.cost``)."""
