"""Tooth defects (tip removal, root crack and pitting on any tooth of either gear) and an
added shaft unbalance.

A defect acts on one tooth, so it meets the mesh once per revolution of its gear. Each defect
tells the mesh-stiffness builder two things: how much of that tooth's tip is gone
(`tip_loss`, m of tip radius) and by what factor the tooth's stiffness is scaled at a given
contact radius (`stiffness_factor`; 0 means the flank does not touch there). Several defects
may be combined in one tuple.

Examples
--------
>>> case_info("tip_2mm").kind, case_info("tip_2mm").size
('tip_removal', 2.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.errors import ConfigError


def _check_tooth(gear: int, tooth: int) -> None:
    if gear not in (1, 2):
        raise ConfigError(f"expected 1 (driving) or 2 (driven), got {gear!r}", key="gear")
    if int(tooth) != tooth or tooth < 0:
        raise ConfigError(f"expected a tooth index >= 0, got {tooth!r}", key="tooth")


@dataclass(frozen=True)
class TipRemoval:
    """``depth_mm`` of the tip removed from one tooth: its tip radius becomes r_a − h.

    On the driving gear the tooth leaves contact early (end of its path); on the driven gear
    it enters late. Either way the double-contact zone at that end shrinks.
    """

    depth_mm: float
    gear: int = 1
    tooth: int = 0

    kind = "tip_removal"
    unit = "mm"

    def __post_init__(self):
        _check_tooth(self.gear, self.tooth)
        if not self.depth_mm >= 0:
            raise ConfigError(f"expected a depth >= 0 mm, got {self.depth_mm!r}", key="depth_mm")

    @property
    def size(self) -> float:
        return float(self.depth_mm)

    def tip_loss(self, pair) -> float:
        return self.depth_mm * 1e-3

    def stiffness_factor(self, pair, r) -> np.ndarray:
        return np.ones_like(np.asarray(r, dtype=float))

    def __str__(self) -> str:
        return f"tip removal {self.depth_mm:g} mm on gear {self.gear} tooth {self.tooth}"


#: Share of a tooth's compliance that is bending of its root section (the rest is Hertz
#: contact, shear and foundation); potential-energy models (Yang & Lin, Chaari) put it near
#: one half for teeth of 20–40 teeth.
BENDING_SHARE = 0.5


@dataclass(frozen=True)
class Crack:
    """A root crack on one tooth, given either as ``severity`` or as ``depth_mm``.

    ``severity`` is the fraction of the tooth's stiffness lost over its whole flank. A depth
    a is converted with a cantilever argument: the crack removes a/s_b of the root section
    (s_b the tooth thickness at the base circle), the bending compliance grows as
    1/(1 − a/s_b)³ and bending is `BENDING_SHARE` of the tooth's compliance.
    """

    severity: float | None = None
    depth_mm: float | None = None
    gear: int = 1
    tooth: int = 0

    kind = "crack"

    def __post_init__(self):
        _check_tooth(self.gear, self.tooth)
        if (self.severity is None) == (self.depth_mm is None):
            raise ConfigError("give exactly one of severity and depth_mm", key="severity")
        if self.severity is not None and not 0.0 <= self.severity < 1.0:
            raise ConfigError(f"expected a severity in [0, 1), got {self.severity!r}",
                              key="severity")
        if self.depth_mm is not None and not self.depth_mm >= 0:
            raise ConfigError(f"expected a depth >= 0 mm, got {self.depth_mm!r}", key="depth_mm")

    @property
    def unit(self) -> str:
        return "mm" if self.depth_mm is not None else ""

    @property
    def size(self) -> float:
        return float(self.depth_mm if self.depth_mm is not None else self.severity)

    def factor(self, pair) -> float:
        """Stiffness of the cracked tooth over the healthy one."""
        if self.severity is not None:
            return 1.0 - self.severity
        ratio = self.depth_mm * 1e-3 / pair.base_tooth_thickness(self.gear)
        if ratio >= 1.0:
            raise ConfigError(f"crack depth {self.depth_mm:g} mm cuts through the tooth",
                              key="depth_mm")
        return 1.0 / (1.0 - BENDING_SHARE + BENDING_SHARE / (1.0 - ratio) ** 3)

    def tip_loss(self, pair) -> float:
        return 0.0

    def stiffness_factor(self, pair, r) -> np.ndarray:
        return np.full(np.shape(r), self.factor(pair))

    def __str__(self) -> str:
        size = (f"{self.depth_mm:g} mm deep" if self.depth_mm is not None
                else f"severity {self.severity:g}")
        return f"crack {size} on gear {self.gear} tooth {self.tooth}"


@dataclass(frozen=True)
class Pitting:
    """Pits over part of one tooth's profile.

    The tooth stiffness is proportional to the loaded face width (k = K b), so pits covering
    ``severity`` of the width scale it by 1 − severity between the radii ``r_from_mm`` and
    ``r_to_mm`` (measured from the working pitch circle, negative towards the root).
    ``severity`` = 1 is a band pitted across the whole width: the flank loses contact there.
    """

    severity: float
    r_from_mm: float = -1.0
    r_to_mm: float = 0.0
    gear: int = 1
    tooth: int = 0

    kind = "pitting"
    unit = ""

    def __post_init__(self):
        _check_tooth(self.gear, self.tooth)
        if not 0.0 <= self.severity <= 1.0:
            raise ConfigError(f"expected a severity in [0, 1], got {self.severity!r}",
                              key="severity")
        if not self.r_from_mm < self.r_to_mm:
            raise ConfigError(f"expected r_from_mm < r_to_mm, got {self.r_from_mm!r} >= "
                              f"{self.r_to_mm!r}", key="r_from_mm")

    @property
    def size(self) -> float:
        return float(self.severity)

    def tip_loss(self, pair) -> float:
        return 0.0

    def stiffness_factor(self, pair, r) -> np.ndarray:
        rw = pair.rw1 if self.gear == 1 else pair.rw2
        h = (np.asarray(r, dtype=float) - rw) * 1e3
        inside = (h >= self.r_from_mm) & (h <= self.r_to_mm)
        return np.where(inside, 1.0 - self.severity, 1.0)

    def __str__(self) -> str:
        return (f"pitting severity {self.severity:g} from {self.r_from_mm:+g} to "
                f"{self.r_to_mm:+g} mm about the pitch circle on gear {self.gear} "
                f"tooth {self.tooth}")


@dataclass(frozen=True)
class Imbalance:
    """An unbalance added to one shaft: ``g_mm`` (mass × radius, g·mm) at ``phase_deg`` from
    its gear's angle zero, on top of the rig's residual one.

    Not a tooth defect: the mesh stiffness ignores it; the dynamics add its rotating force
    U ω² to the gear centre (`offline_model.dynamics`).
    """

    g_mm: float
    gear: int = 1
    phase_deg: float = 0.0

    kind = "imbalance"
    unit = "g·mm"
    tooth = 0  # a shaft has no teeth; tooth 0 satisfies the tooth checks

    def __post_init__(self):
        _check_tooth(self.gear, 0)
        if not self.g_mm >= 0:
            raise ConfigError(f"expected an unbalance >= 0 g·mm, got {self.g_mm!r}",
                              key="g_mm")

    @property
    def size(self) -> float:
        return float(self.g_mm)

    @property
    def unbalance(self) -> float:
        """kg·m."""
        return self.g_mm * 1e-6

    @property
    def phase(self) -> float:
        """rad."""
        return math.radians(self.phase_deg)

    def tip_loss(self, pair) -> float:
        return 0.0

    def stiffness_factor(self, pair, r) -> np.ndarray:
        return np.ones_like(np.asarray(r, dtype=float))

    def __str__(self) -> str:
        return f"unbalance {self.g_mm:g} g·mm at {self.phase_deg:g}° on shaft {self.gear}"


#: The default cases of the diagnostic algorithm. The tip removals are the paper's (1 and
#: 2 mm off one tooth of the driving gear); the 1 mm root crack loses about a third of the
#: tooth's stiffness; the pitting is the typical band just below the pitch line, half the
#: face width pitted.
CASES: dict[str, tuple] = {
    "healthy": (),
    "tip_1mm": (TipRemoval(1.0),),
    "tip_2mm": (TipRemoval(2.0),),
    "crack": (Crack(depth_mm=1.0),),
    "pitting": (Pitting(0.5, r_from_mm=-1.5, r_to_mm=0.0),),
    # 5 g at 50 mm on the driving shaft: with the paper rig's residual 40 g·mm (G6.3) about
    # balance grade G45, a rotor that has lost a balance weight or gathered dirt
    "imbalance": (Imbalance(250.0),),
}


@dataclass(frozen=True)
class CaseInfo:
    """What a case is: ``kind`` is "healthy", a defect kind or "mixed"; ``size`` the size of
    its largest defect in ``unit`` (mm for tip removal and crack depth, g·mm for an
    unbalance, a fraction otherwise).
    """

    name: str
    kind: str
    size: float
    unit: str
    text: str


def describe(defects) -> str:
    """One line naming every defect, or "healthy"."""
    return "; ".join(str(d) for d in defects) or "healthy"


def case_info(name: str, defects=None) -> CaseInfo:
    """Type and size of case ``name`` (from `CASES` unless ``defects`` are given)."""
    if defects is None:
        if name not in CASES:
            raise ConfigError(f"unknown case; known cases are: {', '.join(CASES)}", key=name)
        defects = CASES[name]
    if not defects:
        return CaseInfo(name, "healthy", 0.0, "", "healthy")
    kinds = {d.kind for d in defects}
    big = max(defects, key=lambda d: d.size)
    kind = kinds.pop() if len(kinds) == 1 else "mixed"
    return CaseInfo(name, kind, big.size, big.unit, describe(defects))
