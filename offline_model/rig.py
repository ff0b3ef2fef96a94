"""A test rig described in TOML: gears, bearings, housings, drive train, load and sensors.

The file gives the paper's §5 "initial data" (teeth, module, width, ratio, bearings, speed,
load) and the physical values a model needs beyond them, in the units its key names say
(``_mm``, ``_um``, ``_deg``, ``_rpm`` or SI). `load_rig` validates it with `monitor.schema`
and converts it to SI in a `Rig`. The shipped ``rigs/paper.toml`` documents every value the
paper does not give.

Examples
--------
>>> rig = load_rig()
>>> rig.pair.teeth, round(rig.speed_rpm)
((30, 30), 1487)
"""

from __future__ import annotations

import copy
import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from numba import njit

from monitor.errors import ConfigError
from monitor.schema import Field, check, load_toml

from .emission import EmissionSource
from .geometry import GearPair
from .sensors import Accelerometer, AESensor, TorqueFlange

PAPER_RIG = Path(__file__).with_name("rigs") / "paper.toml"


class RigError(ConfigError):
    """A rig description is missing a value, has a wrong one, or describes no working gear."""


def _pos(doc: str, **kw) -> Field:
    return Field(float, minimum=0.0, exclusive=True, doc=doc, **kw)


def _nonneg(doc: str, **kw) -> Field:
    return Field(float, minimum=0.0, doc=doc, **kw)


SPEC = {
    "name": Field(str, default="", doc="what the rig is"),
    "geometry": Field(dict, spec={
        "z1": Field(int, minimum=8, doc="teeth of the driving gear"),
        "z2": Field(int, minimum=8, doc="teeth of the driven gear"),
        "module_mm": _pos("module, mm"),
        "face_width_mm": _pos("face width, mm"),
        "pressure_angle_deg": Field(float, default=20.0, minimum=10.0, maximum=35.0,
                                    doc="standard pressure angle, degrees"),
        "addendum": Field(float, default=1.0, minimum=0.0, maximum=2.0, exclusive=True,
                          doc="addendum coefficient h_a*"),
        "shift1": Field(float, default=0.0, minimum=-1.0, maximum=1.0,
                        doc="profile-shift coefficient of gear 1"),
        "shift2": Field(float, default=0.0, minimum=-1.0, maximum=1.0,
                        doc="profile-shift coefficient of gear 2"),
        "backlash_um": _nonneg("normal backlash along the line of action, µm"),
        "centre_distance_error_um": Field(float, default=0.0, minimum=-1000.0, maximum=1000.0,
                                          doc="mounting error of the centre distance, µm"),
    }),
    "operation": Field(dict, spec={
        "speed_rpm": _pos("mean speed of the driving gear, rpm"),
        "load_torque_Nm": Field(float, default=None, minimum=0.0,
                                doc="load torque on the driven shaft, N·m; absent: the "
                                    "torque at which the motor curve runs at speed_rpm"),
        "grid_speed_rpm": Field(list, default=[],
                                doc="speeds of the driving gear the thresholds are also "
                                    "computed at, rpm, increasing"),
        "grid_load_torque_Nm": Field(list, default=[],
                                     doc="load torques the thresholds are also computed at, "
                                         "N·m, increasing"),
    }),
    "gears": Field(dict, spec={
        "mass1_kg": _pos("mass carried by the centre of gear 1, kg"),
        "mass2_kg": _pos("mass carried by the centre of gear 2, kg"),
        "inertia1_kgm2": _pos("polar inertia of gear 1 with hub, kg·m²"),
        "inertia2_kgm2": _pos("polar inertia of gear 2 with hub, kg·m²"),
        "mesh_damping_ratio": Field(float, minimum=0.0, maximum=1.0,
                                    doc="mesh damping ratio on the equivalent mass"),
    }),
    "bearings": Field(dict, spec={
        "hertz_stiffness": _pos("lumped Hertz contact stiffness, N/m^1.5"),
        "clearance_um": _nonneg("radial internal clearance (centre play ± half), µm"),
        "restitution": Field(float, minimum=0.0, maximum=1.0,
                             doc="coefficient of restitution e_n"),
        "damping_coefficient": Field(float, default=0.75, minimum=0.0,
                                     doc="a_b of eq. 17 (Lankarani–Nikravesh: 3/4)"),
        "impact_velocity": _pos("smallest penetration rate the damping is scaled by, m/s"),
    }),
    "imbalance": Field(dict, default={}, spec={
        "shaft1_g_mm": _nonneg("residual unbalance of gear 1 with its shaft, g·mm",
                               default=0.0),
        "shaft1_phase_deg": Field(float, default=0.0, minimum=-360.0, maximum=360.0,
                                  doc="its angle from gear 1's angle zero, degrees"),
        "shaft2_g_mm": _nonneg("residual unbalance of gear 2 with its shaft, g·mm",
                               default=0.0),
        "shaft2_phase_deg": Field(float, default=0.0, minimum=-360.0, maximum=360.0,
                                  doc="its angle from gear 2's angle zero, degrees"),
    }),
    "housing": Field(dict, spec={
        "mass_kg": _pos("vibrating mass of each bearing housing, kg"),
        "stiffness_N_m": _pos("vertical stiffness of the housing mounting, N/m"),
        "damping_ratio": Field(float, minimum=0.0, maximum=1.0,
                               doc="damping ratio of the housing on its mounting"),
    }),
    "motor": Field(dict, spec={
        "kind": Field(str, choices=("kloss", "speed_control"),
                      doc="mains-fed induction motor or a speed-controlled drive"),
        "sync_rpm": _pos("synchronous speed, rpm"),
        "breakdown_torque_Nm": _pos("breakdown (pull-out) torque, N·m"),
        "breakdown_slip": Field(float, minimum=0.0, maximum=1.0, exclusive=True,
                                doc="slip at breakdown torque"),
        "inertia_kgm2": _pos("rotor inertia, kg·m²"),
        "speed_gain": _nonneg("speed controller proportional gain, N·m·s/rad",
                              default=0.5),
        "speed_integral_gain": _nonneg("speed controller integral gain, N·m/rad",
                                       default=20.0),
    }),
    "shafts": Field(dict, spec={
        "input_stiffness_Nm_rad": _pos("torsional stiffness motor–gear 1, N·m/rad"),
        "output_stiffness_Nm_rad": _pos("torsional stiffness gear 2–load, N·m/rad"),
        "damping_ratio": Field(float, minimum=0.0, maximum=1.0,
                               doc="damping ratio of each shaft's torsional mode"),
    }),
    "load": Field(dict, spec={
        "inertia_kgm2": _pos("inertia of the load machine, kg·m²"),
    }),
    "acoustic_emission": Field(dict, default={}, spec={
        "friction_coefficient": Field(float, default=0.3, minimum=0.0, maximum=2.0,
                                      doc="friction of the dry flanks (AE only)"),
        "radiated_fraction": Field(float, default=1e-6, minimum=0.0, maximum=1.0,
                                   doc="share of the friction power radiated as elastic "
                                       "waves"),
        "loss_factor": Field(float, default=0.01, minimum=0.0, maximum=1.0, exclusive=True,
                             doc="structural loss factor of the housing near the AE "
                                 "sensor's resonance"),
        "wave_transmission": Field(float, default=0.1, minimum=0.0, maximum=1.0,
                                   doc="share of a contact-force change reaching the "
                                       "sensor's housing"),
        "f_lo_hz": _pos("high-pass corner of the emission, Hz", default=20_000.0),
    }),
    "sensors": Field(dict, default={}, spec={
        "vs_f_lo_hz": _pos("accelerometer low corner, Hz", default=1.0),
        "vs_f_hi_hz": _pos("accelerometer high corner, Hz", default=15_000.0),
        "vs_noise_rms": _nonneg("accelerometer noise, m/s² RMS", default=0.0),
        "ae_resonance_hz": _pos("AE sensor resonance, Hz", default=75_000.0),
        "ae_q": _pos("AE sensor quality factor", default=4.0),
        "ae_peak_sensitivity_db": Field(float, default=69.0,
                                        doc="AE sensor peak sensitivity, dB ref 1 V/(m/s)"),
        "ae_f_hp_hz": _pos("AE preamplifier AC-coupling corner, Hz", default=10.0),
        "ae_noise_rms": _nonneg("AE channel noise, V RMS", default=0.0),
        "torque_f_hi_hz": _pos("torque flange bandwidth (−3 dB), Hz", default=1000.0),
        "torque_noise_rms": _nonneg("torque flange noise, N·m RMS", default=0.0),
    }),
    "uncertainty": Field(dict, default={},
                         doc="'section.key' = [low, high]: the plausible range of a value "
                             "the rig file assumes"),
}


@dataclass(frozen=True)
class ParameterRange:
    """The plausible range of one assumed value of a rig file, in the file's units.

    Attributes
    ----------
    key : str
        ``"section.key"`` of the rig file (``"housing.stiffness_N_m"``).
    low, high : float
    log : bool
        Sampled uniformly in log (both ends > 0) rather than linearly.
    """

    key: str
    low: float
    high: float

    @property
    def log(self) -> bool:
        return self.low > 0

    def at(self, u: float) -> float:
        """The value a fraction ``u`` (0 … 1) of the way through the range."""
        if self.log:
            return self.low * (self.high / self.low) ** u
        return self.low + (self.high - self.low) * u


def _ranges(table: dict, file: str) -> tuple[ParameterRange, ...]:
    out = []
    for key, bounds in table.items():
        where = f"uncertainty.{key}"
        section, _, name = key.partition(".")
        spec = SPEC.get(section)
        target = spec.spec.get(name) if spec is not None and spec.spec else None
        if target is None or target.type is not float:
            raise RigError("expected 'section.key' of a number in the rig file", file, where)
        if not (isinstance(bounds, list) and len(bounds) == 2 and all(
                isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)):
            raise RigError(f"expected [low, high], got {bounds!r}", file, where)
        lo, hi = (float(b) for b in bounds)
        if not lo < hi:
            raise RigError(f"expected low < high, got {bounds!r}", file, where)
        for b in (lo, hi):  # each end must be a value the key itself accepts
            check({name: b}, {name: replace(target, default=None)}, file, section)
        out.append(ParameterRange(key, lo, hi))
    return tuple(out)


@dataclass(frozen=True)
class Rig:
    """A rig in SI units (m, kg, s, N, rad).

    Attributes are named after the TOML keys without unit suffixes; `pair` is the gear
    geometry, `accelerometer`, `ae_sensor` and `torque_sensor` the sensors, `source` the file
    it came from and `digest` the SHA-256 of that file; `emission` the contact's acoustic
    emission. `grid_speed_rpm` and
    `grid_load_torque` are the operating grid of the thresholds (empty when not given).
    `unbalance1`, `unbalance2` are each shaft's residual unbalance (kg·m) at the angles
    `unbalance_phase1`, `unbalance_phase2` (rad) from its gear's angle zero. `uncertainty`
    holds the plausible ranges of the values the file assumes, `table` the file's contents
    (`varied` builds a rig from them with other values).
    """

    name: str
    source: str
    digest: str
    pair: GearPair
    backlash: float
    centre_distance_error: float
    speed_rpm: float
    load_torque: float
    mass1: float
    mass2: float
    inertia1: float
    inertia2: float
    mesh_damping_ratio: float
    bearing_stiffness: float
    bearing_clearance: float
    restitution: float
    bearing_damping: float
    impact_velocity: float
    housing_mass: float
    housing_stiffness: float
    housing_damping_ratio: float
    motor_kind: str
    sync_speed: float
    breakdown_torque: float
    breakdown_slip: float
    motor_inertia: float
    speed_gain: float
    speed_integral_gain: float
    input_stiffness: float
    output_stiffness: float
    shaft_damping_ratio: float
    load_inertia: float
    unbalance1: float
    unbalance_phase1: float
    unbalance2: float
    unbalance_phase2: float
    emission: EmissionSource
    accelerometer: Accelerometer
    ae_sensor: AESensor
    torque_sensor: TorqueFlange
    grid_speed_rpm: tuple[float, ...]
    grid_load_torque: tuple[float, ...]
    uncertainty: tuple[ParameterRange, ...] = ()
    table: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def speed(self) -> float:
        """Mean speed of gear 1, rad/s."""
        return self.speed_rpm * math.pi / 30.0

    @property
    def mesh_frequency(self) -> float:
        """Hz."""
        return self.pair.mesh_frequency(self.speed_rpm)

    def motor_torque(self, omega: float) -> float:
        """Kloss-curve torque of the motor at shaft speed ``omega`` (rad/s), N·m."""
        return kloss_torque(omega, self.sync_speed, self.breakdown_torque, self.breakdown_slip)

    def driven_at(self, speed_rpm: float, load_torque: float) -> Rig:
        """This rig on a speed-controlled drive, running at ``speed_rpm`` (gear 1) under
        ``load_torque`` (N·m): a test rig that changes its speed runs a speed-controlled
        motor (the rig's controller gains), whatever its `motor_kind`."""
        return replace(self, motor_kind="speed_control", speed_rpm=float(speed_rpm),
                       load_torque=float(load_torque))

    def varied(self, values: Mapping[str, float]) -> Rig:
        """This rig with some of its file's values replaced: ``{"section.key": value}`` in
        the file's units (the keys of `uncertainty`, or any other)."""
        table = copy.deepcopy(self.table)
        for key, value in values.items():
            section, _, name = key.partition(".")
            table.setdefault(section, {})[name] = value
        return _validated(table, self.source, self.digest)


@njit(cache=True)
def kloss_torque(omega: float, sync: float, t_k: float, s_k: float) -> float:
    """Kloss curve T = 2 T_k / (s/s_k + s_k/s), s = 1 − ω/ω_sync (N·m, rad/s)."""
    s = 1.0 - omega / sync
    if s == 0.0:
        return 0.0
    return 2.0 * t_k / (s / s_k + s_k / s)


def _axis(values: list, file: str, key: str, limit: float | None = None) -> tuple[float, ...]:
    """A grid axis: increasing numbers > 0 (and below ``limit``)."""
    out = []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v > 0 and (limit is None or v < limit)):
            bound = "" if limit is None else f" and < {limit:g}"
            raise RigError(f"expected a number > 0{bound}, got {v!r}", file, f"{key}[{i}]")
        if out and not v > out[-1]:
            raise RigError(f"expected increasing values, got {v!r} after {out[-1]!r}", file,
                           f"{key}[{i}]")
        out.append(float(v))
    return tuple(out)


def _rig_from(table: dict, file: str, digest: str) -> Rig:
    t = check(table, SPEC, file)
    g, op, ge, be, ho = (t[k] for k in ("geometry", "operation", "gears", "bearings", "housing"))
    mo, sh, lo = t["motor"], t["shafts"], t["load"]
    se = check(t["sensors"], SPEC["sensors"].spec, file, "sensors")
    im = check(t["imbalance"], SPEC["imbalance"].spec, file, "imbalance")
    em = check(t["acoustic_emission"], SPEC["acoustic_emission"].spec, file,
               "acoustic_emission")
    pair = GearPair(g["z1"], g["z2"], g["module_mm"] * 1e-3, g["face_width_mm"] * 1e-3,
                    math.radians(g["pressure_angle_deg"]), g["addendum"], g["shift1"],
                    g["shift2"])
    if not pair.s_start > 0.0:
        raise RigError("the driven gear's tip reaches past the driving gear's base circle "
                       "(interference): fewer teeth or a smaller addendum", file,
                       "geometry.addendum")
    if not pair.contact_ratio >= 1.0:
        raise RigError(f"contact ratio {pair.contact_ratio:.3f} < 1: the teeth cannot hand the "
                       "load over (more teeth, a larger module or addendum)", file,
                       "geometry.addendum")
    sync = mo["sync_rpm"] * math.pi / 30.0
    speed = op["speed_rpm"] * math.pi / 30.0
    torque = op["load_torque_Nm"]
    if torque is None:
        if not speed < sync:
            raise RigError(f"an induction motor runs below its synchronous speed "
                           f"{mo['sync_rpm']:g} rpm; give load_torque_Nm or a lower speed",
                           file, "operation.speed_rpm")
        torque = kloss_torque(speed, sync, mo["breakdown_torque_Nm"], mo["breakdown_slip"])
    if not torque < mo["breakdown_torque_Nm"]:
        raise RigError(f"load torque {torque:g} N·m stalls the motor (breakdown torque "
                       f"{mo['breakdown_torque_Nm']:g} N·m)", file, "operation.load_torque_Nm")
    return Rig(
        name=t["name"], source=file, digest=digest, pair=pair,
        backlash=g["backlash_um"] * 1e-6,
        centre_distance_error=g["centre_distance_error_um"] * 1e-6,
        speed_rpm=op["speed_rpm"], load_torque=torque,
        mass1=ge["mass1_kg"], mass2=ge["mass2_kg"], inertia1=ge["inertia1_kgm2"],
        inertia2=ge["inertia2_kgm2"], mesh_damping_ratio=ge["mesh_damping_ratio"],
        bearing_stiffness=be["hertz_stiffness"], bearing_clearance=be["clearance_um"] * 1e-6,
        restitution=be["restitution"], bearing_damping=be["damping_coefficient"],
        impact_velocity=be["impact_velocity"],
        housing_mass=ho["mass_kg"], housing_stiffness=ho["stiffness_N_m"],
        housing_damping_ratio=ho["damping_ratio"],
        motor_kind=mo["kind"], sync_speed=sync, breakdown_torque=mo["breakdown_torque_Nm"],
        breakdown_slip=mo["breakdown_slip"], motor_inertia=mo["inertia_kgm2"],
        speed_gain=mo["speed_gain"], speed_integral_gain=mo["speed_integral_gain"],
        input_stiffness=sh["input_stiffness_Nm_rad"],
        output_stiffness=sh["output_stiffness_Nm_rad"], shaft_damping_ratio=sh["damping_ratio"],
        load_inertia=lo["inertia_kgm2"],
        unbalance1=im["shaft1_g_mm"] * 1e-6, unbalance_phase1=math.radians(im["shaft1_phase_deg"]),
        unbalance2=im["shaft2_g_mm"] * 1e-6, unbalance_phase2=math.radians(im["shaft2_phase_deg"]),
        emission=EmissionSource(em["friction_coefficient"], em["radiated_fraction"],
                                em["loss_factor"], ho["mass_kg"], em["wave_transmission"],
                                ge["mass1_kg"], em["f_lo_hz"]),
        accelerometer=Accelerometer(se["vs_f_lo_hz"], se["vs_f_hi_hz"], se["vs_noise_rms"]),
        ae_sensor=AESensor(se["ae_resonance_hz"], se["ae_q"],
                           10 ** (se["ae_peak_sensitivity_db"] / 20.0), se["ae_f_hp_hz"],
                           se["ae_noise_rms"]),
        torque_sensor=TorqueFlange(se["torque_f_hi_hz"], se["torque_noise_rms"]),
        grid_speed_rpm=_axis(op["grid_speed_rpm"], file, "operation.grid_speed_rpm"),
        grid_load_torque=_axis(op["grid_load_torque_Nm"], file, "operation.grid_load_torque_Nm",
                               mo["breakdown_torque_Nm"]),
        uncertainty=_ranges(t["uncertainty"], file), table=copy.deepcopy(table),
    )


def load_rig(path: str | Path | None = None) -> Rig:
    """Load and validate a rig file; ``None`` loads the shipped paper rig.

    Raises
    ------
    RigError
        Naming the file and the key of a missing, mistyped, out-of-range or inconsistent value.
    """
    path = Path(path) if path is not None else PAPER_RIG
    try:
        table = load_toml(path)
    except ConfigError as exc:
        raise RigError(exc.message, exc.file, exc.key) from None
    return _validated(table, str(path), hashlib.sha256(path.read_bytes()).hexdigest())


def rig_from_table(table: dict, name: str = "<table>") -> Rig:
    """Validate a rig given as a dict (as parsed from TOML); ``name`` stands for the file."""
    return _validated(table, name, "")


def _validated(table: dict, file: str, digest: str) -> Rig:
    """`_rig_from` with every `ConfigError` a `RigError` (same file and key)."""
    try:
        return _rig_from(table, file, digest)
    except RigError:
        raise
    except ConfigError as exc:
        raise RigError(exc.message, exc.file, exc.key) from None
