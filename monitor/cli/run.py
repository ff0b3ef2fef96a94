"""``gearwatch run --config rig.toml``: the monitor daemon."""

from __future__ import annotations

import logging
import sys

from monitor.runtime.config import load_config


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run the monitor daemon on a rig configuration",
                       description="Run the monitor: acquire, decompose, detect, publish. "
                                   "SIGTERM, Ctrl-C or Ctrl-Break stops it cleanly. A "
                                   "configuration that can never work stops it at start with "
                                   "exit status 2; a source that fails is a sensor fault, "
                                   "retried.")
    p.add_argument("--config", required=True, metavar="FILE", help="rig configuration (TOML)")
    p.add_argument("--forever", action="store_true",
                   help="keep running after every source has ended (wait for a signal)")
    p.set_defaults(func=run)


def run(args) -> int:
    from monitor.runtime.daemon import Daemon

    if not args.verbose:
        logging.getLogger().setLevel(logging.INFO)
    config = load_config(args.config)
    daemon = Daemon(config)
    daemon.install_signal_handlers()
    status = daemon.run(until_sources_end=not args.forever)
    print(f"gearwatch: the run ended: {daemon.end_reason()}; journal and baselines in "
          f"{config.state_dir}", file=sys.stderr)
    return status
