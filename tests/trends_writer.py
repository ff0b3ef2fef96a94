"""A monitor's trend output, fed at real time until it is killed: the victim of the crash
test of the embedded trend store.

    python trends_writer.py STATE_DIR SEED

Hands a window of channel ``vs`` to a `TrendOutput` every 0.1 s (stream time 0.1, 0.2, …),
the channel state every second and an alarm every 2 s, and prints the index of each window
after handing it over.
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

import numpy as np
from alarms import make_alarm

from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.events import ChannelState
from monitor.outputs.base import OutputContext
from monitor.outputs.trends import TrendOutput


def main(state_dir: str, seed: int) -> None:
    context = OutputContext(rig="crash", channels=("vs",), state_dir=Path(state_dir))
    out = TrendOutput.from_config("trends", {"retention": {"raw": "10s", "1s": "2m"}},
                                  context).open()
    bands = band_table(10_000.0, 2)
    rng = np.random.default_rng(seed)
    start = time.monotonic()
    for i in itertools.count():
        t = 0.1 * (i + 1)
        time.sleep(max(0.0, start + t - time.monotonic()))
        v = rng.uniform(1.0, 2.0, (1, len(bands)))
        out.publish_features("vs", FeatureBatch(np.array([t]), v, 2 * v, v / 2, bands))
        if i % 10 == 9:
            out.publish_state([ChannelState("vs", t, "alert")])
        if i % 20 == 19:
            out.publish_alarm(make_alarm(seed * 1000 + i, "vs", rig="crash", t=t))
        print(i, flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
