"""Benchmark suite 'drivers'."""

from monitor.bench import Result


def run(quick: bool = False) -> list[Result]:
    return []
