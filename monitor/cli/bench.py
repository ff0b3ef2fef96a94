"""``gearwatch bench [SUITE ...] [--json] [--quick]``."""

from __future__ import annotations

import importlib
import json
import sys

from monitor.bench import SUITES, Result
from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="measure speed and memory on this machine, as ratios",
                       description=__doc__)
    p.add_argument("suites", nargs="*", metavar="SUITE",
                   help=f"suites to run ({', '.join(SUITES)}); default: all")
    p.add_argument("--json", action="store_true", help="print results as JSON")
    p.add_argument("--quick", action="store_true", help="smaller data, fewer repeats")
    p.set_defaults(func=run)


def _table(results: list[Result]) -> str:
    rows = [("suite", "benchmark", "value", "ratio", "reference", "target", "")]
    for r in results:
        ratio = "" if r.ratio is None else f"{r.ratio:.2f}x"
        sign = "≥ " if r.higher_is_better else "≤ "
        target = "" if r.target is None else f"{sign}{r.target:g}x"
        mark = {True: "ok", False: "MISS", None: ""}[r.ok]
        rows.append((r.suite, r.name, f"{r.value:.4g} {r.unit}", ratio, r.reference or "",
                     target, mark))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
                     for row in rows)


def run(args) -> int:
    unknown = sorted(set(args.suites) - set(SUITES))
    if unknown:
        raise GearwatchError(f"unknown bench suite {unknown[0]!r}; choose from {', '.join(SUITES)}")
    results: list[Result] = []
    for name in args.suites or SUITES:
        mod = importlib.import_module(f"monitor.bench.{name}")
        if not args.json:
            print(f"running {name} …", file=sys.stderr, flush=True)
        results += mod.run(quick=args.quick)
    if args.json:
        json.dump([r.as_dict() for r in results], sys.stdout, indent=2)
        print()
    else:
        print(_table(results))
    return 0
