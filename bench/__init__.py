"""Benchmarks: ``python -m bench`` prints every ``bench/bench_*.py`` module's figures."""
