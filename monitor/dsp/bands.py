"""The octave band table of an L-level dyadic wavelet decomposition.

At sampling rate ``fs`` with ``L`` levels the paper names the bands ``d1`` (fs/4 – fs/2),
``d2`` (fs/8 – fs/4), …, ``dL`` and the approximation ``aL`` (0 – fs/2^(L+1)).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Band:
    """One band of the decomposition.

    Attributes
    ----------
    name : str
        ``"d<j>"`` for a detail band, ``"a<L>"`` for the approximation.
    level : int
        Decomposition level j (1 … L); the approximation carries L. 0 for an order-domain
        indicator (`indicator_bands`), which a channel's arrays carry in a band's place.
    is_approx : bool
        True for ``aL``.
    f_lo, f_hi : float
        Nominal band limits, Hz.
    """

    name: str
    level: int
    is_approx: bool
    f_lo: float
    f_hi: float

    def __str__(self) -> str:
        if self.level == 0:  # an indicator (`indicator_bands`): no frequency band
            return self.name
        return f"{self.name} ({self.f_lo:g}–{self.f_hi:g} Hz)"


def band_table(fs: float, levels: int) -> tuple[Band, ...]:
    """Bands ``d1 … dL, aL`` of an ``levels``-level decomposition at ``fs`` Hz.

    Examples
    --------
    >>> [str(b) for b in band_table(10_000, 2)]
    ['d1 (2500–5000 Hz)', 'd2 (1250–2500 Hz)', 'a2 (0–1250 Hz)']
    """
    if not fs > 0:
        raise ValueError(f"sampling rate fs must be > 0 Hz, got {fs!r}")
    if int(levels) != levels or levels < 1:
        raise ValueError(f"levels must be a whole number >= 1, got {levels!r}")
    levels = int(levels)
    nyq = fs / 2.0
    bands = [Band(f"d{j}", j, False, nyq / 2**j, nyq / 2 ** (j - 1)) for j in range(1, levels + 1)]
    bands.append(Band(f"a{levels}", levels, True, 0.0, nyq / 2**levels))
    return tuple(bands)


def band_names(levels: int) -> tuple[str, ...]:
    """Names ``("d1", …, "dL", "aL")`` in the order every array in the package uses."""
    return tuple(f"d{j}" for j in range(1, levels + 1)) + (f"a{levels}",)


def indicator_bands(names) -> tuple[Band, ...]:
    """Order-domain indicators (``fm4``, ``mesh30_1x`` …) as the "bands" of a channel's
    arrays: level 0, no frequency limits.

    Examples
    --------
    >>> [str(b) for b in indicator_bands(["fm0", "fm4"])]
    ['fm0', 'fm4']
    """
    return tuple(Band(str(n), 0, False, 0.0, 0.0) for n in names)
