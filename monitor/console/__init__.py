"""The operator's console in the browser (``gearwatch console``): the hall of rigs, a rig's
channels against their baselines and limits, a channel's trend, the alarm history, and the
commands (acknowledge, learn, forget) given from the page by a logged-in operator.

- `monitor.console.hub`: the Zenoh side (queries, commands and their outcomes, live features),
  over the fleet view's session (`monitor.fleet.watch`);
- `monitor.console.users`: the users file (hashed passwords) and the logins;
- `monitor.console.app`: the Starlette application, pages and server-sent events;
- `monitor.console.server`: uvicorn on its own thread, on loopback unless told otherwise;
- ``static/``: the pages, their scripts, and uPlot (MIT, vendored with its licence).
"""
