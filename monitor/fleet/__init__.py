"""The fleet view: every rig of a Zenoh network at a glance (``gearwatch fleet``).

- `monitor.fleet.state`: what is known of each rig and channel, alarms counted once;
- `monitor.fleet.watch`: the Zenoh session that feeds it (alarms, operating points,
  liveliness, status queries, the catch-up from each rig's alarms queryable);
- `monitor.fleet.table`: the live terminal table;
- `monitor.fleet.router`: the configuration of the Zenoh router rigs and fleet views meet at.

The pages in the browser are the console's (`monitor.console`).
"""
