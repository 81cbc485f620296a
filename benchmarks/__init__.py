"""Benchmarks of the pipeline and the planner (JSON under ``artifacts/bench/``).

Each module is run by a ``make bench-*`` target as ``python -m benchmarks.<name>``; no library
module imports one.
"""
