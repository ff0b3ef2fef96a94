"""Contact regimes: where the model's nonlinearities act.

The mesh of eq. 8 and the bearings of eq. 18 are linear springs (Hertzian in the bearings)
as long as the driving flanks stay in contact and every journal stays pressed against its
race; backlash and bearing clearance only matter when the dynamic forces undo the static
ones. `regime_fractions` measures, from a run's mesh record, the share of time in each
regime:

- ``driving``: the driving flanks touch (one or two tooth pairs);
- ``separated``: no flank touches, the teeth fly through the backlash;
- ``back``: the back flanks touch (rattle);
- ``journal_free``: at least one journal coordinate lies inside its bearing clearance.

`sweep` runs the rig on its speed-controlled drive over loads and speeds for every case,
steady or while the drive slows down, and returns these fractions with the extremes of the
mesh force.

What the paper rig shows (docs/validation.md): in steady running every excitation of the
model grows with the load, so no load separates the flanks; the back flanks take over when
the drive decelerates the load's inertia faster than the load torque would (J α > T, a
light load), the flanks part once per revolution past 2.05 mm of tip removal (no double
contact left), and an unbalance lifts the journals where its rotating force exceeds a light
load's bearing force.

Examples
--------
>>> rows = sweep(load_rig(), ("healthy",), loads=(0.1, 1.26), speeds=(1487.0,))
... # doctest: +SKIP
>>> rows[0].separated > 0                                            # doctest: +SKIP
True
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from .defects import CASES
from .dynamics import MESH_COLUMNS, GearModel
from .rig import Rig
from .stiffness import mesh_stiffness

REGIMES = ("driving", "separated", "back", "journal_free")


def regime_fractions(mesh: dict | np.ndarray) -> dict[str, float]:
    """Share of the mesh record's rows in each of `REGIMES` (``mesh``: a `Simulation.mesh`
    dict or the ``(rows, len(MESH_COLUMNS))`` array of `GearModel.advance`)."""
    if not isinstance(mesh, dict):
        mesh = {c: mesh[:, i] for i, c in enumerate(MESH_COLUMNS)}
    contact, free = np.asarray(mesh["contact"]), np.asarray(mesh["journals"])
    n = max(contact.size, 1)
    return {"driving": float(np.count_nonzero(contact > 0)) / n,
            "separated": float(np.count_nonzero(contact == 0)) / n,
            "back": float(np.count_nonzero(contact < 0)) / n,
            "journal_free": float(np.count_nonzero(free > 0)) / n}


@dataclass(frozen=True)
class RegimeRow:
    """One run of a sweep: the case, its operating point and the shares of `REGIMES`, with
    the smallest and largest mesh force (N)."""

    case: str
    speed_rpm: float
    load_torque: float
    backlash_um: float
    driving: float
    separated: float
    back: float
    journal_free: float
    force_min: float
    force_max: float

    def to_dict(self) -> dict:
        return asdict(self)


def run_regimes(rig: Rig, defects=(), stiffness=None, duration: float = 0.3,
                transient: float = 0.2, dt: float = 1e-6,
                deceleration: float = 0.0) -> tuple[dict[str, float], np.ndarray]:
    """Regime shares and the mesh force of one run of ``rig`` with ``defects``: the model
    alone (no sensors), ``transient`` s discarded, then ``duration`` s at 100 kHz, during
    which a speed-controlled drive's reference falls at ``deceleration`` rpm/s."""
    model = GearModel(rig, defects, stiffness)
    model.advance(round(transient / dt), dt)
    if deceleration:
        model.set_speed_reference(model.speed_reference, -deceleration * math.pi / 30.0)
    _, mesh, _ = model.advance(round(duration / dt), dt, mesh_every=10)
    return regime_fractions(mesh), mesh[:, MESH_COLUMNS.index("force")]


def sweep(rig: Rig, cases: Sequence[str], loads: Sequence[float], speeds: Sequence[float],
          backlash_um: Sequence[float] | None = None, duration: float = 0.3,
          transient: float = 0.2, dt: float = 1e-6, deceleration: float = 0.0,
          progress: Callable[[int, int], None] | None = None) -> list[RegimeRow]:
    """Every case at every (speed rpm, load N·m, backlash µm) on the rig's speed-controlled
    drive, steady or slowing at ``deceleration`` rpm/s; ``backlash_um`` None keeps the
    rig's. Rows come case-major, then speed, backlash, load."""
    backlashes = [rig.backlash * 1e6] if backlash_um is None else list(backlash_um)
    tables = {c: mesh_stiffness(rig.pair, CASES[c]) for c in cases}
    total = len(cases) * len(speeds) * len(backlashes) * len(loads)
    rows = []
    for case in cases:
        for speed in speeds:
            for b in backlashes:
                for load in loads:
                    r = replace(rig.driven_at(speed, load), backlash=b * 1e-6)
                    shares, force = run_regimes(r, CASES[case], tables[case], duration,
                                                transient, dt, deceleration)
                    rows.append(RegimeRow(case, float(speed), float(load), float(b),
                                          **shares, force_min=float(force.min()),
                                          force_max=float(force.max())))
                    if progress:
                        progress(len(rows), total)
    return rows
