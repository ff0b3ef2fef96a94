"""`gearwatch bench`: speed and memory measured on this machine, as ratios to a reference.

Every figure is reported against a reference measured in the same run on the same data
(e.g. `pywt.wavedec`), because shared machines are noisy. Each suite is a module of this
package with ``run(quick: bool) -> list[Result]``.
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import psutil

#: suite name -> module in this package
SUITES = ("dsp", "model", "drivers", "daemon", "trends", "scale", "console")


@dataclass
class Result:
    """One benchmark figure.

    Attributes
    ----------
    suite, name : str
        Where it belongs and what was measured.
    value : float
        The measured figure in `unit` (e.g. samples/s).
    unit : str
    reference : str or None
        What the ratio is taken against (measured in the same run).
    ratio : float or None
        value / reference value (or reference time / our time: larger is better).
    target : float or None
        The ratio the project promises; `ok` compares against it.
    higher_is_better : bool
        Direction of `ratio` against `target`.
    note : str
    target_text : str
        The target as people write it (``"≥ 100 MS/s"``, ``"< 200 MB for 2 GB"``) where it is
        not a plain multiple of the reference; `target_label` otherwise says ``"≥ 4×"``.
    meaning : str
        What `ratio` is, where ``"× reference"`` (``"of reference"`` for figures that should
        be small) does not say it.
    """

    suite: str
    name: str
    value: float
    unit: str
    reference: str | None = None
    ratio: float | None = None
    target: float | None = None
    higher_is_better: bool = True
    note: str = ""
    target_text: str = ""
    meaning: str = ""

    @property
    def ok(self) -> bool | None:
        if self.target is None or self.ratio is None:
            return None
        return self.ratio >= self.target if self.higher_is_better else self.ratio <= self.target

    @property
    def target_label(self) -> str:
        """The target, ``""`` for none."""
        if self.target_text or self.target is None:
            return self.target_text
        return f"{'≥' if self.higher_is_better else '≤'} {self.target:g}×"

    @property
    def ratio_meaning(self) -> str:
        """What the ratio is: ``"× pywt.wavedec, whole array"``, ``""`` without one."""
        if self.meaning or self.reference is None:
            return self.meaning
        return f"{'×' if self.higher_is_better else 'of'} {self.reference}"

    def as_dict(self) -> dict:
        return {**asdict(self), "ok": self.ok}


def best_time(fn: Callable[[], object], repeat: int = 5, min_time: float = 0.05) -> float:
    """Best wall time of ``fn()`` in seconds over ``repeat`` rounds of at least ``min_time``.

    The minimum is the figure least disturbed by other load on a shared machine.
    """
    fn()  # warm up (JIT compile, caches)
    best = float("inf")
    for _ in range(repeat):
        gc.collect()
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        best = min(best, dt / n)
    return best


def _family() -> list[psutil.Process]:
    me = psutil.Process()
    return [me, *me.children(recursive=True)]


def cpu_seconds() -> float:
    """CPU time of this process and of the ones it started (the rerun recorder), s: those
    running now and those ended."""
    ended = os.times()
    # the clock of this process is exact; /proc's per-process figures move in coarse steps
    total = time.process_time() + ended.children_user + ended.children_system
    for p in _family()[1:]:
        try:
            t = p.cpu_times()
        except psutil.Error:  # ended meanwhile
            continue
        total += t.user + t.system
    return total


def resident_bytes() -> int:
    """Resident memory of this process and of the ones it started, bytes."""
    total = 0
    for p in _family():
        try:
            total += p.memory_info().rss
        except psutil.Error:
            continue
    return total
