"""Helpers of the explorer's tests, also used by benchmarks/bench_explorer.py and scripts/screenshots.py."""
