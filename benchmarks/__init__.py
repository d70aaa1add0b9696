"""Micro-benchmarks run from the repository root (`python -m benchmarks.NAME`); not shipped."""
