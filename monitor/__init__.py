"""gearwatch monitor, in layers that import one way:

- `monitor.dsp`: the streaming DSP core (bands, lifting, dwt, features, pipeline);
- `monitor.detection`: profile, baseline, thresholds, health, detector;
- `monitor.outputs`: the alarm journal, Zenoh, CAN, rerun;
- `monitor.runtime`: configuration, channel, rig, daemon, replay validation, demo;
- `monitor.cli` and `monitor.bench`: the command line and the benchmarks.

`errors`, `schema`, `events` and `atomic` are shared by all of them.
"""

__version__ = "0.1.0"

from monitor.kernels import use_user_cache

use_user_cache()  # before numba is first imported: it reads NUMBA_CACHE_DIR once
