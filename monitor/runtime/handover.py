"""`Handover`: a channel's bounded queue of blocks, from its source's reader to the workers."""

from __future__ import annotations

import math
import threading
from collections import deque

from drivers import Block


def within(first: Block, last: Block, seconds: float) -> bool:
    """Whether the blocks from ``first`` to ``last`` span at most ``seconds`` of stream, to half
    a sample: their times are sums of floats, and 20 blocks of 10 ms may span 0.2 s plus or
    minus a rounding error."""
    return last.t_end - first.t0 <= seconds + 0.5 / last.fs


class Handover:
    """A bounded FIFO of a channel's blocks and sentinels, as `queue.Queue` but taken a run at
    a time.

    A worker takes what waits up to one run of blocks (`take`) under one lock, and wakes the
    reader waiting for room once. `queue.Queue.get` would wake it for every block: when the
    queues are full (a daemon behind, or a replay as fast as it is taken) each wake-up is a
    switch of thread and of the GIL.

    Parameters
    ----------
    maxsize : int
        Items it holds at most.
    """

    def __init__(self, maxsize: int):
        self.maxsize = maxsize
        self._items: deque = deque()
        self._room = threading.Condition(threading.Lock())

    def __len__(self) -> int:
        return len(self._items)

    def put(self, item, timeout: float = 0.0) -> bool:
        """Append ``item``, waiting up to ``timeout`` s for room; False if none came."""
        with self._room:
            if len(self._items) >= self.maxsize and not self._room.wait_for(
                    lambda: len(self._items) < self.maxsize, timeout):
                return False
            self._items.append(item)
            return True

    def holds_run(self, seconds: float, until: float = math.inf) -> bool:
        """Whether `take` would give a whole run now: a sentinel waits, the queue is full, or
        its blocks span ``seconds`` of stream or reach stream time ``until`` (to half a
        sample)."""
        with self._room:
            items = self._items
            if not items:
                return False
            first, last = items[0], items[-1]
            if not (isinstance(first, Block) and isinstance(last, Block)) \
                    or len(items) >= self.maxsize:
                return True
            return last.t_end >= min(first.t0 + seconds, until) - 0.5 / last.fs

    def take(self, seconds: float = 0.0) -> list:
        """The oldest item and, while they are blocks that span at most ``seconds`` of stream
        together (`within`), the blocks after it (a sentinel ends the run); empty if none
        waits."""
        with self._room:
            items = self._items
            if not items:
                return []
            run = [items.popleft()]
            first = run[0]
            while items and isinstance(run[-1], Block):
                if isinstance(items[0], Block) and not within(first, items[0], seconds):
                    break
                run.append(items.popleft())
            self._room.notify()
            return run
