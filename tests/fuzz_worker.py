"""Runs fuzz cases in a child process under a memory limit, one JSON line per case.

Run as ``python tests/fuzz_worker.py``: reads ``{"id", "action", "path"}`` lines on stdin
and answers each on stdout with ``{"id", "status", "type", "message", "rss_mb",
"peak_mb"}``. The status is ``"ok"`` (the input was accepted), ``"error"`` (a
`GearwatchError`) or ``"crash"`` (any other exception). ``peak_mb`` is the process's peak
resident memory during the case (the kernel's high-water mark, reset before every case),
``rss_mb`` that peak less what the process held before the case. The address space is
limited (`LIMIT_BYTES` above the start), so a reader that tries to allocate gigabytes gets a
`MemoryError` instead of taking the machine down. `run` starts the worker, feeds it cases and
kills it when one takes longer than its time cap, then goes on in a new worker.
"""

from __future__ import annotations

import json
import os
import resource
import select
import subprocess
import sys
import time
from pathlib import Path

LIMIT_BYTES = 1 << 30


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def _reset_peak() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def _replay(path: str) -> str:
    from drivers.replay import ReplaySource

    n = 0
    with ReplaySource(path, block_size=4096) as src:
        for block in src:
            n += block.samples.size
    return f"{n} samples"


def _dta(path: str) -> str:
    from drivers.pocket_ae2 import PocketAE2Source

    replayed = _replay(path)
    with PocketAE2Source(path) as src:
        n = sum(b.samples.size for b in src)
    return f"{replayed}; pocket_ae2: {n} samples, {len(src.hits)} hits"


def _config(path: str) -> str:
    from monitor.runtime.config import load_config
    from monitor.runtime.daemon import Daemon

    daemon = Daemon(load_config(path))  # what `gearwatch run` does before it starts
    daemon.rig.close()
    return f"{len(daemon.config.sources)} sources"


def _rig(path: str) -> str:
    from offline_model.rig import load_rig

    return load_rig(path).name


def _commands(path: str) -> str:
    from drivers.mtx1054 import load_commands

    return load_commands(path).model["name"]


def _profile(path: str) -> str:
    from monitor.detection.profile import load_profile

    return ", ".join(load_profile(path).channels)


def _baseline(path: str) -> str:
    from monitor.detection.baseline import load_baselines

    return load_baselines(path).channel


_SCOPE = None


def _scpi(path: str) -> str:
    global _SCOPE
    from fuzz_corpus import SCPI_OPTIONS
    from scpi_server import ScopeServer

    from drivers.mtx1054 import MTX1054Source

    if _SCOPE is None:
        _SCOPE = ScopeServer(timeout=0.5).__enter__()
    _SCOPE.fetch_reply = Path(path).read_bytes()
    with MTX1054Source(_SCOPE.resource, **SCPI_OPTIONS) as src:
        n = sum(b.samples.size for b in src)
    return f"{n} samples"


def _journal(path: str) -> str:
    from monitor.outputs import Journal

    with Journal(path) as j:  # repaired as the daemon's start repairs it
        text = f"{len(j)} alarms, {len(j.latched())} latched"
    with Journal(path) as j:  # and whole after it
        return text if f"{len(j)} alarms, {len(j.latched())} latched" == text else "differs"


def _trends(path: str) -> str:
    import numpy as np

    from monitor.dsp.bands import band_table
    from monitor.dsp.features import FeatureBatch
    from monitor.outputs import OutputContext, create_output

    folder = Path(path).parent
    out = create_output("trends", {"path": Path(path).name, "interval": 0.05},
                        OutputContext(rig="rig", channels=("vs",), state_dir=folder)).open()
    try:
        v = np.ones((1, 3))
        out.publish_features("vs", FeatureBatch(np.array([0.1]), v, v, v,
                                                band_table(1000.0, 2)))
        out.flush()
        return out.trouble() or "written"
    finally:
        out.close()


ACTIONS = {"replay": _replay, "dta": _dta, "config": _config, "rig": _rig,
           "commands": _commands, "profile": _profile, "baseline": _baseline, "scpi": _scpi,
           "journal": _journal, "trends": _trends}


def serve() -> None:
    from monitor.errors import GearwatchError

    out = os.fdopen(os.dup(1), "w")
    sys.stdout = sys.stderr  # nothing a case prints may corrupt the answers
    for name in ("drivers.replay", "drivers.pocket_ae2", "drivers.mtx1054", "nptdms",
                 "pyuff", "monitor.runtime.daemon", "offline_model.rig",
                 "monitor.detection.profile", "monitor.detection.baseline",
                 "monitor.outputs.journal", "monitor.outputs.trends"):
        __import__(name)
    size = _status_kb("VmSize") * 1024
    resource.setrlimit(resource.RLIMIT_AS, (size + LIMIT_BYTES, resource.RLIM_INFINITY))
    out.write("ready\n")
    out.flush()
    for line in sys.stdin:
        case = json.loads(line)
        measured = _reset_peak()
        before = _status_kb("VmRSS")
        answer = {"id": case["id"]}
        try:
            answer.update(status="ok", message=ACTIONS[case["action"]](case["path"]))
        except GearwatchError as exc:
            answer.update(status="error", type=type(exc).__name__, message=str(exc))
        except BaseException as exc:  # noqa: BLE001 - what the corpus is looking for
            answer.update(status="crash", type=type(exc).__name__, message=str(exc)[:300])
        peak = _status_kb("VmHWM")
        answer["rss_mb"] = (peak - before) / 1024 if measured else None
        answer["peak_mb"] = peak / 1024 if measured else None
        out.write(json.dumps(answer) + "\n")
        out.flush()


def _start(env: dict | None) -> subprocess.Popen:
    here = Path(__file__).resolve().parent
    proc = subprocess.Popen(
        [sys.executable, str(here / "fuzz_worker.py")], stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=here.parent, text=True,
        env={**os.environ, "MALLOC_ARENA_MAX": "2", "OPENBLAS_NUM_THREADS": "1",
             **(env or {})})
    if proc.stdout.readline().strip() != "ready":
        proc.kill()
        raise RuntimeError("the fuzz worker did not start")
    return proc


def run(cases, time_cap: float = 10.0, env: dict | None = None) -> dict[str, dict]:
    """Run ``cases`` (with ``id``, ``action``, ``path``); answers by case id.

    A case that takes longer than ``time_cap`` s is a ``"hang"``; one that kills the worker
    is a ``"died"``; the remaining cases go on in a new worker.
    """
    results: dict[str, dict] = {}
    proc = None
    try:
        for case in cases:
            if proc is None:
                proc = _start(env)
            proc.stdin.write(json.dumps({"id": case.id, "action": case.action,
                                         "path": case.path}) + "\n")
            proc.stdin.flush()
            t0 = time.monotonic()
            ready, _, _ = select.select([proc.stdout], [], [], time_cap)
            line = proc.stdout.readline() if ready else ""
            if line:
                results[case.id] = {**json.loads(line), "seconds": time.monotonic() - t0}
                continue
            status = "hang" if not ready else "died"
            results[case.id] = {"id": case.id, "status": status, "type": status,
                                "message": f"no answer within {time_cap:g} s"
                                if status == "hang" else "the worker died", "rss_mb": None,
                                "seconds": time.monotonic() - t0}
            proc.kill()
            proc.wait()
            proc = None
    finally:
        if proc is not None:
            proc.stdin.close()
            proc.wait(timeout=10)
    return results


if __name__ == "__main__":
    serve()
