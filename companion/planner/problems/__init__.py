"""Benchmark problems for the generic planner (:mod:`companion.planner.abt`)."""
