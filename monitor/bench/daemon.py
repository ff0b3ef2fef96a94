"""Benchmark suite 'daemon'."""

from monitor.bench import Result


def run(quick: bool = False) -> list[Result]:
    return []
