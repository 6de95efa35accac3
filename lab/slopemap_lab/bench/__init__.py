"""Benchmarks that print numbers, never assert times.

Every benchmark module exposes ``run(*, quick: bool) -> list[Result]``. Ratios are taken against a
baseline measured in the same run, because the machine is shared and noisy.
"""
