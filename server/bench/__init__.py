"""Benchmarks run by ``clp bench NAME``."""
