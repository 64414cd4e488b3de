"""Benchmark suites, cells, executors, the replay cache and the results files."""

from stereoloc_gym.bench.runner import BenchError, run_suite
from stereoloc_gym.bench.suites import SuiteError, load_suite, suite_names

__all__ = [
    "BenchError",
    "SuiteError",
    "load_suite",
    "run_suite",
    "suite_names",
]
