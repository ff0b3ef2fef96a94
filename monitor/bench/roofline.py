"""The machine's float64 multiply-add throughput on one core, and what a DWT needs of it.

A ratio to pywt travels badly between processors (pywt's own speed varies more than twice
between two x86 machines); a share of what the core can do at all travels well. The roofline
here is measured, not looked up: `fma_rate` times a kernel of independent multiply-add chains
(four accumulations over an array that stays in the L1 cache, which the compiler spreads
over the vector lanes and units), so it is the peak numba reaches on this machine with the
same compiler flags as the DSP kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from monitor.bench import best_time
from monitor.dsp.lifting import Program

#: Length of the array the chains run over: small enough for L1, long enough to hide the
#: loop's overhead.
_LENGTH = 1024
#: Multiply-adds per element and pass (`_chains`' accumulators).
_PER_ELEMENT = 4


@njit(cache=True, nogil=True, fastmath={"contract", "reassoc"}, _nrt=False)
def _chains(x, passes, c):
    # Reassociation lets each sum split over vector lanes and unrolled copies: many
    # independent chains, so the throughput of the FMA units shows, not their latency.
    s0 = s1 = s2 = s3 = 0.0
    for _ in range(passes):
        for i in range(x.shape[0]):
            v = x[i]
            s0 += v * c[0]
            s1 += v * c[1]
            s2 += v * c[2]
            s3 += v * c[3]
    return s0 + s1 + s2 + s3


def fma_rate(quick: bool = False) -> float:
    """Float64 multiply-adds per second one core sustains, best of a few rounds.

    Parameters
    ----------
    quick : bool
        Fewer, shorter rounds.
    """
    x = np.random.default_rng(1).standard_normal(_LENGTH)
    c = np.array([0.5, 0.25, 0.125, 0.0625])
    passes = 500 if quick else 2000
    t = best_time(lambda: _chains(x, passes, c), repeat=3 if quick else 5, min_time=0.01)
    return _PER_ELEMENT * _LENGTH * passes / t


def dwt_fmas_per_sample(program: Program, levels: int) -> float:
    """Multiply-adds the lifting program needs per input sample over ``levels`` levels.

    Per coefficient pair one per step tap and one per output scaling; level j takes
    2^−j pairs per input sample. db5 at L = 9: 12 per pair, 11.98 per input sample.
    """
    per_pair = sum(len(s.offsets) for s in program.steps) + 2
    return per_pair * sum(0.5**j for j in range(1, levels + 1))
