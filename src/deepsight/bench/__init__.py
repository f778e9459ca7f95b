"""Benchmarks: they print figures and ratios (speed, latency, throughput); they are not tests."""
