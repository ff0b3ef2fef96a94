"""The offline nonlinear spur-gear model of the paper and the diagnostic algorithm built on it.

Modules: `geometry` (gear pair, line of action), `stiffness` (Kuang & Yang mesh stiffness per
tooth pair), `defects` (tip removal, crack, pitting; the default `CASES`), `rig` (a rig
described in TOML; ``rigs/paper.toml`` is the paper's), `dynamics` (the equations of motion
and their numba integrator), `sensors` (accelerometer and AE sensor transfer functions) and
`simulate` (sensor signals at any output rate, streamed or in one go).
"""
