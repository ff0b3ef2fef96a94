"""Runs ``gearwatch`` and kills it with SIGKILL at one step of an alarm's way out.

Run as ``python tests/crash_worker.py STEP TRACE ARGS...``: ``gearwatch ARGS...`` runs as
usual, but the steps of the first latched band alarm's way out are counted, from its journal
record to the end of `monitor.runtime.rig.RigMonitor._write_state` that persists the detector
state it changed: every ``os.write`` and ``os.fsync`` (the journal's records,
``detector.json`` written beside), ``os.replace`` (``detector.json`` renamed over), every
output's ``publish_alarm``, and that ``_write_state`` returning. Only the calls of the thread
that journaled the alarm count. Each step is appended to the file TRACE as it completes; right
after step number STEP (from 1) the process kills itself with SIGKILL, as a power cut or the
OOM killer would. STEP 0 never kills: its TRACE lists every step there is.

Nothing in the monitor knows of this: the functions it calls are wrapped here, in the child
process only, and each wrapper calls the real one.
"""

from __future__ import annotations

import functools
import os
import signal
import sys
import threading

from monitor.cli import main
from monitor.outputs import base
from monitor.runtime.rig import RigMonitor

STEP, TRACE = int(sys.argv[1]), sys.argv[2]
_lock = threading.Lock()
_state = {"thread": None, "done": 0, "over": False}


def _latched_alarm(name: str, args: tuple) -> bool:
    """Whether this call writes the journal record of a latched band alarm."""
    if name != "os.write" or len(args) < 2 or not isinstance(args[1], bytes | bytearray):
        return False
    data = bytes(args[1])
    return (data.startswith(b'{"alarm":') and b'"latched":true' in data
            and b'"band":null' not in data)


def _step(name: str) -> None:
    with _lock:
        _state["done"] += 1
        with open(TRACE, "a", encoding="utf-8") as trace:
            trace.write(f"{name}\n")
        if _state["done"] == STEP:
            os.kill(os.getpid(), signal.SIGKILL)


def _counted(name: str, fn, last: bool = False):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        me = threading.get_ident()
        arming = _state["thread"] is None and not _state["over"] and _latched_alarm(name, args)
        result = fn(*args, **kwargs)
        if arming:
            _state["thread"] = me
        if _state["thread"] == me:
            _step(name)
            if last:
                _state["thread"], _state["over"] = None, True
        return result
    return wrapper


for _name in ("write", "fsync", "replace"):
    setattr(os, _name, _counted(f"os.{_name}", getattr(os, _name)))
RigMonitor._write_state = _counted("RigMonitor._write_state", RigMonitor._write_state,
                                    last=True)
_output_class = base.output_class


def _output_class_counted(kind: str):
    cls = _output_class(kind)
    if "publish_alarm" in vars(cls) and not hasattr(cls.publish_alarm, "__wrapped__"):
        cls.publish_alarm = _counted(f"{kind}.publish_alarm", cls.publish_alarm)
    return cls


base.output_class = _output_class_counted

if __name__ == "__main__":
    sys.exit(main(sys.argv[3:]))
