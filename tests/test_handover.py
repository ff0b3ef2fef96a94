"""The hand-over of a channel's blocks from its reader to the workers."""

import threading

import numpy as np

from drivers import Block
from monitor.runtime.handover import Handover
from monitor.runtime.rig import merge

END = object()


def blocks(n: int, seconds: float = 0.01, fs: float = 1000.0) -> list[Block]:
    size = round(seconds * fs)
    return [Block("vs", i * seconds, fs, np.zeros(size), i) for i in range(n)]


def test_take_gives_one_item_or_a_run_of_blocks_in_order():
    q = Handover(100)
    for b in blocks(10):
        assert q.put(b)
    assert [b.seq for b in q.take()] == [0]
    # 0.05 s of stream from block 1 on: blocks 1-5, the last one ending at 0.06 s
    assert [b.seq for b in q.take(0.05)] == [1, 2, 3, 4, 5]
    assert [b.seq for b in q.take(1.0)] == [6, 7, 8, 9]
    assert q.take(1.0) == [] and len(q) == 0


def test_a_run_and_its_merge_agree_on_its_length_whatever_the_rounding():
    # 10 ms blocks of a 2 MHz channel timed as a replay times them: 20 of them span 0.2 s
    # give or take a rounding error, whichever block they start from; a run of 0.2 s is all
    # 20, merged into one block
    for start in range(100):
        q = Handover(100)
        for i in range(start, start + 30):
            q.put(Block("ae", 4.0 + i * 20_000 / 2e6, 2e6, np.zeros(20_000), i))
        run = q.take(0.2)
        assert len(run) == 20, start
        assert len(merge(run, 0.2)) == 1, start


def test_a_sentinel_ends_a_run():
    q = Handover(100)
    first, second = blocks(2), blocks(4)[2:]
    for item in (*first, END, *second):
        q.put(item)
    assert q.take(1.0)[-1] is END
    assert [b.seq for b in q.take(1.0)] == [2, 3]
    q.put(END)
    assert q.take(1.0) == [END]


def test_holds_run_tells_whether_a_take_would_give_a_whole_run():
    q = Handover(8)
    assert not q.holds_run(0.05)
    for b in blocks(4):  # 0.04 s of stream
        q.put(b)
    assert not q.holds_run(0.05) and q.holds_run(0.04) and q.holds_run(0.0)
    q.put(blocks(5)[4])
    assert q.holds_run(0.05)
    assert [b.seq for b in q.take(0.05)] == [0, 1, 2, 3, 4]
    q.put(blocks(1)[0])
    q.put(END)  # a run that ends here is whole
    assert q.holds_run(1.0)
    q.take(1.0)
    for b in blocks(8):  # full: the reader waits for room, so the run is what there is
        q.put(b)
    assert q.holds_run(1.0)


def test_holds_run_up_to_a_stream_time_takes_what_reaches_it():
    q = Handover(8)
    for b in blocks(3):  # 0.03 s of stream
        q.put(b)
    assert not q.holds_run(0.2, until=0.035)
    assert q.holds_run(0.2, until=0.03) and q.holds_run(0.2, until=-np.inf)
    assert q.holds_run(0.02, until=1.0)  # a whole run comes first


def test_a_full_handover_refuses_until_a_take_makes_room():
    q = Handover(2)
    a, b, c = blocks(3)
    assert q.put(a) and q.put(b)
    assert not q.put(c) and not q.put(c, timeout=0.05)
    assert len(q) == 2
    put = []
    waiting = threading.Thread(target=lambda: put.append(q.put(c, timeout=30.0)))
    waiting.start()
    waiting.join(timeout=0.2)
    assert waiting.is_alive()  # it waits for room
    assert q.take() == [a]
    waiting.join(timeout=30.0)
    assert put == [True]
    assert q.take(1.0) == [b, c]
