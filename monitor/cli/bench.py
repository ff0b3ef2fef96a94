"""``gearwatch bench [SUITE ...] [--json] [--quick]``: speed and memory on this machine.

Each figure is a ratio to a reference measured in the same run on the same data, because
shared machines are noisy. Exit status 1 when a figure misses its target.
"""

from __future__ import annotations

import importlib
import json
import logging
import sys
import textwrap
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext

from monitor.bench import SUITES, Result
from monitor.errors import GearwatchError

#: Widths of the table's columns; with their gaps the table holds within 100 columns.
_NAME, _VALUE, _RATIO, _TARGET = 39, 14, 7, 17


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="measure speed and memory on this machine, as ratios",
                       description=__doc__.split("\n\n", 1)[1].replace("\n", " "))
    p.add_argument("suites", nargs="*", metavar="SUITE",
                   help=f"suites to run ({', '.join(SUITES)}); default: all")
    p.add_argument("--json", action="store_true", help="print results as JSON")
    p.add_argument("--quick", action="store_true", help="smaller data, fewer repeats")
    p.set_defaults(func=run)


def table(results: list[Result]) -> str:
    """The results, one row each (a long name or unit wraps), the ratio's meaning and the
    note (how it was measured, the spread of repeats, the load beside it) below."""
    suite = max([len("suite"), *(len(r.suite) for r in results)])
    head = (f"{'suite':<{suite}}  {'benchmark':<{_NAME}}  {'value':>{_VALUE}}  "
            f"{'ratio':>{_RATIO}}  {'target':<{_TARGET}} ")
    lines = [head.rstrip(), "-" * len(head)]
    for r in results:
        value = f"{r.value:.4g} {r.unit}"
        values = [value] if len(value) <= _VALUE else [f"{r.value:.4g}", r.unit]
        names = textwrap.wrap(r.name, _NAME) or [""]
        ratio = "" if r.ratio is None else f"{r.ratio:.3g}×"
        mark = {True: "ok", False: "MISSED", None: ""}[r.ok]
        for i in range(max(len(names), len(values))):
            name = names[i] if i < len(names) else ""
            v = values[i] if i < len(values) else ""
            row = f"{r.suite if i == 0 else '':<{suite}}  {name:<{_NAME}}  {v:>{_VALUE}}"
            if i == 0:
                row += f"  {ratio:>{_RATIO}}  {r.target_label:<{_TARGET}} {mark}"
            lines.append(row.rstrip())
        for label, text in (("ratio", r.ratio_meaning), ("note", r.note)):
            if text:
                lines += textwrap.wrap(f"{label}: {text}", len(head) - suite - 2,
                                       initial_indent=" " * (suite + 4),
                                       subsequent_indent=" " * (suite + 6 + len(label)))
    missed = sum(r.ok is False for r in results)
    lines.append(f"{sum(r.ok is not None for r in results)} figures with a target, "
                 f"{missed} missed" + ("" if not missed else
                                       " (a busy machine misses too: run it again idle)"))
    return "\n".join(lines)


class _HeldBack(logging.Filter):
    """Keeps the log lines below ERROR of the measured runs out of the output, counting them:
    the daemons measured log what a rig's would (a short baseline, a lagging channel), which
    says nothing of the figures."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            return True
        if not getattr(record, "held_back", False):  # once, whatever the handlers
            record.held_back = True
            self.count += 1
        return False


@contextmanager
def held_back() -> Iterator[_HeldBack]:
    """Within: the log handlers of the root logger pass errors only; yields the counter."""
    held = _HeldBack()
    handlers = list(logging.getLogger().handlers)
    for h in handlers:
        h.addFilter(held)
    try:
        yield held
    finally:
        for h in handlers:
            h.removeFilter(held)


def run(args) -> int:
    unknown = sorted(set(args.suites) - set(SUITES))
    if unknown:
        raise GearwatchError(f"unknown bench suite {unknown[0]!r}; choose from {', '.join(SUITES)}")
    modules = {}
    for name in args.suites or SUITES:  # every reference first, before minutes of measuring
        try:
            modules[name] = importlib.import_module(f"monitor.bench.{name}")
        except ModuleNotFoundError as exc:
            raise GearwatchError(f"bench suite {name!r} measures against {exc.name}, which is "
                                 "not installed: pip install 'gearwatch[bench]'") from None
    results: list[Result] = []
    with held_back() if not args.verbose else nullcontext() as held:
        for name, mod in modules.items():
            if not args.json:
                print(f"running {name} …", file=sys.stderr, flush=True)
            results += mod.run(quick=args.quick)
    if held is not None and held.count:
        print(f"{held.count} log lines of the measured runs left out (gearwatch -v bench "
              "shows them)", file=sys.stderr)
    if args.json:
        json.dump([r.as_dict() for r in results], sys.stdout, indent=2)
        print()
    else:
        print(table(results))
    return 1 if any(r.ok is False for r in results) else 0
