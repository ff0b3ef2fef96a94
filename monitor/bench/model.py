"""Benchmark suite 'model': speed of the offline gear model on this machine.

- ``integrator``: simulated seconds per wall second of the numba leapfrog at dt = 1 µs on the
  paper rig, as a ratio to real time (target ≥ 8).
- ``simulate``: the same including sensors, anti-aliasing and resampling to VS 10 kHz and
  AE 100 kHz.
- ``vs_solve_ivp``: the integrator against scipy's adaptive ``solve_ivp`` (RK45) on the same
  right-hand side over a short span, as the ratio of wall time per simulated second.
- ``thresholds``: wall time of the diagnostic algorithm for the paper rig against its 30 s
  budget, as ``gearwatch model thresholds`` runs it: healthy + 4 defect cases, 2 s each at
  the nominal point and 1 s each at the 9 points of the rig's operating grid, VS and AE,
  2 worker processes (``--quick``: 0.5 s per case everywhere).
- ``uncertainty``: wall time of the uncertainty sampling ``gearwatch model thresholds
  --uncertainty`` adds: 16 rigs drawn from the paper rig's ranges, healthy + 4 cases × 1 s
  each, VS and AE, 2 workers (``--quick``: 2 rigs × 0.5 s); no target, its own figure.
"""

from __future__ import annotations

import time

from scipy.integrate import solve_ivp

from monitor.bench import Result, best_time
from offline_model.diagnostics import Settings, build_profile, run_study
from offline_model.dynamics import GearModel
from offline_model.rig import load_rig
from offline_model.simulate import Simulator

DT = 1e-6


def run(quick: bool = False) -> list[Result]:
    rig = load_rig()
    span = 0.02 if quick else 0.1
    model = GearModel(rig)
    t_model = best_time(lambda: model.advance(round(span / DT), DT), repeat=3 if quick else 5)
    model_rate = span / t_model

    sim = Simulator(rig, transient=0.0)
    t_sim = best_time(lambda: sim.advance(span), repeat=3 if quick else 5)
    sim_rate = span / t_sim

    ref = GearModel(rig)

    def fun(t, y):
        return ref.rate(y)

    ivp_span = 2e-4 if quick else 1e-3
    fun(0.0, ref.y)  # compiled already; warm the call path
    t0 = time.perf_counter()
    out = solve_ivp(fun, (0.0, ivp_span), ref.y, method="RK45", rtol=1e-6, atol=1e-12)
    t_ivp = time.perf_counter() - t0
    ivp_rate = ivp_span / t_ivp
    note = f"RK45 rtol 1e-6, {out.nfev} right-hand sides over {ivp_span * 1e3:g} ms"

    settings = Settings(duration=0.5, grid_duration=0.5) if quick else Settings()
    t0 = time.perf_counter()
    study = run_study(settings=settings, workers=2)
    build_profile(study)
    t_thresholds = time.perf_counter() - t0
    points = len(study.grid.points) if study.grid else 0

    samples = 2 if quick else 16
    t0 = time.perf_counter()
    run_study(settings=settings, workers=2, grid=False, uncertainty=samples)
    t_uncertainty = time.perf_counter() - t0
    return [
        Result("model", "integrator", model_rate, "simulated s / wall s", "real time",
               model_rate, 8.0, True, "paper rig, dt = 1 µs, one core"),
        Result("model", "simulate", sim_rate, "simulated s / wall s", "real time", sim_rate,
               None, True, "with sensors and resampling to VS 10 kHz + AE 100 kHz"),
        Result("model", "vs_solve_ivp", model_rate, "simulated s / wall s",
               "scipy solve_ivp RK45 on the same rhs", model_rate / ivp_rate, None, True, note),
        Result("model", "thresholds", t_thresholds, "s", "30 s budget", t_thresholds / 30.0,
               1.0, False, f"paper rig, healthy + 4 cases × {settings.duration:g} s nominal "
                           f"and × {settings.grid_duration:g} s at {points} grid points, "
                           "VS and AE, 2 workers", target_text="≤ 30 s", meaning="÷ 30 s"),
        Result("model", "uncertainty", t_uncertainty, "s", "the thresholds run",
               t_uncertainty / t_thresholds, None, False,
               f"{samples} rigs drawn, healthy + 4 cases × {settings.grid_duration:g} s each "
               "(and the nominal point), VS and AE, 2 workers",
               meaning="× the thresholds run's wall time"),
    ]
