"""gearwatch monitor, in layers that import one way, lowest first (each imports its own layer
and those below it; ``tests/test_layering.py`` holds the order and checks every import):

- `monitor.dsp`: the streaming DSP core (bands, lifting, dwt, features, pipeline, speed, order),
  which imports nothing else of the project;
- `errors`, `schema`, `events`, `atomic`, `portable`, `writes` and `net`: shared by every layer
  above;
- `monitor.detection`: profile, channel profile, baseline, thresholds, health, detector;
- the packages `offline_model` (the paper's model, which writes profiles) and `drivers` (whose
  simulated rig runs it);
- `monitor.trends`: the trend history, its stores and queries;
- `monitor.outputs`: the alarm journal, Zenoh, CAN, rerun, and the trend history's writer;
- `monitor.runtime`: configuration, channel, rig, daemon, replay validation, demo;
- `monitor.fleet`: the fleet view and the Zenoh router rigs and fleet views meet at;
- `monitor.bench`, then `monitor.cli`: the benchmarks and the command line.
"""

__version__ = "0.1.0"

from monitor.kernels import use_user_cache

use_user_cache()  # before numba is first imported: it reads NUMBA_CACHE_DIR once
