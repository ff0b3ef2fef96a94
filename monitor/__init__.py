"""gearwatch monitor: the streaming DSP core, the detector, the outputs and the daemon.

The DSP modules (`bands`, `lifting`, `dwt`, `features`, `pipeline`) import nothing else of
the project, so the offline model and the online monitor compute bands with one piece of code.
"""

__version__ = "0.1.0"
