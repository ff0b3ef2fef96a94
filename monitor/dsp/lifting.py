"""Lifting factorization of an orthogonal wavelet filter bank, derived from pywt's filters.

The analysis of pywt (any mode but periodization) is, for pair index n of the input,
``cA[n] = Σ_j dec_lo[j]·x[2n+1−j]`` and likewise ``cD`` with ``dec_hi``. With the polyphase
channels ``x0[n] = x[2n]`` and ``x1[n] = x[2n+1]`` this is ``[cA; cD] = P(z)·[x0; x1]`` with

    P00 = Σ_i dec_lo[2i+1] z^−i    P01 = Σ_i dec_lo[2i] z^−i
    P10 = Σ_i dec_hi[2i+1] z^−i    P11 = Σ_i dec_hi[2i] z^−i

where ``z^m`` applied to a channel reads it m pairs ahead. The Laurent-polynomial Euclidean
algorithm reduces the top row of P by column operations (each one a lifting step applied to
the input) until it is a monomial and a zero; the determinant being a monomial, one more
step makes P diagonal or anti-diagonal, which is the final scaling. Each division has several
valid quotients; all are tried (branch and bound) and the factorization whose largest
coefficient is smallest is kept, because large coefficients cancel and lose accuracy.

The result is a `Program`: in-place steps on numbered channels that `monitor.dsp.dwt` runs as
its kernel. A wavelet whose best factorization is still ill-conditioned, or that does not
reproduce pywt, gets the polyphase filter bank itself as its program (four multiply-add
steps into two zeroed accumulator channels): same contract, about twice the arithmetic.
db1–db36 and coif1–coif17 factorize (largest coefficient ≤ 1 up to db29, < 1.5 up to
db36). db37, db38 and the sym family take the filter bank; pywt's sym filters are
orthogonal only to ~1e-12 while a lifting factorization is exactly so, which keeps it
~3e-13 away from pywt.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pywt

#: A lifting factorization whose largest coefficient exceeds this is not used.
MAX_COEFFICIENT = 8.0
#: Largest deviation from pywt's convolution, relative to max|x|, a program may have.
MAX_ERROR = 1e-13
#: Deviation up to which taps that only carry pywt's departure from paraunitarity are dropped.
TRIM_ERROR = 1e-14


class WaveletError(ValueError):
    """The wavelet is unknown to pywt or is not a two-channel orthogonal filter bank."""


@dataclass(frozen=True)
class Step:
    """``channel[target][n] += Σ_k coefs[k]·channel[source][n + offsets[k]]``."""

    target: int
    source: int
    offsets: tuple[int, ...]
    coefs: tuple[float, ...]


@dataclass(frozen=True)
class Output:
    """``coefficient[n] = scale·channel[channel][n + offset]``."""

    channel: int
    offset: int
    scale: float


@dataclass(frozen=True)
class Program:
    """A pair-rate analysis program: channels 0, 1 hold x[2n], x[2n+1]; the rest start at 0.

    Attributes
    ----------
    wavelet : str
    kind : str
        ``"lifting"`` or ``"filterbank"`` (the fallback).
    n_channels : int
    steps : tuple[Step, ...]
        Applied in order.
    approx, detail : Output
    max_coefficient : float
        Largest |coefficient| among the steps.
    error : float
        Measured max deviation from pywt's convolution over max|x| on a random signal.
    """

    wavelet: str
    kind: str
    n_channels: int
    steps: tuple[Step, ...]
    approx: Output
    detail: Output
    max_coefficient: float
    error: float

    def margins(self) -> tuple[tuple[int, int], ...]:
        """Per step, the pairs ``(lo, hi)`` it cannot update at either end of a buffer.

        Run on a buffer of ``size`` pairs, step s updates its target on ``[lo, size − hi)``
        only: there all it reads has been computed by the steps before it.
        """
        lo = [0] * self.n_channels
        hi = [0] * self.n_channels
        out = []
        for s in self.steps:
            lo[s.target] = max(lo[s.target], lo[s.source] - min(s.offsets))
            hi[s.target] = max(hi[s.target], hi[s.source] + max(s.offsets))
            out.append((lo[s.target], hi[s.target]))
        return tuple(out)

    def support(self) -> tuple[int, int]:
        """Pairs ``(before, after)`` around pair n that the program reads to output pair n.

        ``after`` > 0 means the steps read ahead of the data; those inputs have zero net
        weight, so the streaming kernel pads them with zeros.
        """
        lo = [0] * self.n_channels
        hi = [0] * self.n_channels
        for s, margin in zip(self.steps, self.margins(), strict=True):
            lo[s.target], hi[s.target] = margin
        before = max(lo[o.channel] - o.offset for o in (self.approx, self.detail))
        after = max(hi[o.channel] + o.offset for o in (self.approx, self.detail))
        return max(before, 0), max(after, 0)

    def apply(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference (non-streaming, numpy) run on a whole even-length signal, zeros outside.

        Returns ``(cA, cD)`` with ``len(x)//2`` coefficients each, as the first coefficients of
        ``pywt.dwt(x, wavelet, mode="zero")``.
        """
        x = np.asarray(x, dtype=np.float64)
        n = len(x) // 2
        before, after = self.support()
        ch = np.zeros((self.n_channels, before + n + after))
        ch[0, before : before + n] = x[0 : 2 * n : 2]
        ch[1, before : before + n] = x[1 : 2 * n : 2]
        size = ch.shape[1]
        for s in self.steps:
            acc = np.zeros(size)
            for off, c in zip(s.offsets, s.coefs, strict=True):
                lo, hi = max(0, -off), min(size, size - off)
                acc[lo:hi] += c * ch[s.source, lo + off : hi + off]
            ch[s.target] += acc
        idx = np.arange(before, before + n)
        return tuple(o.scale * ch[o.channel, idx + o.offset] for o in (self.approx, self.detail))


# --- Laurent polynomials: (coefficients ascending in degree, lowest degree) -----------------


def _divide(a, alo, b, blo, top):
    """Quotient and remainder of a / b cancelling ``top`` leading coefficients of a.

    The remaining ``len(q) − top`` trailing coefficients of a are cancelled too, so the
    remainder keeps ``len(b) − 1`` coefficients in the middle.
    """
    la, lb = len(a), len(b)
    lq = la - lb + 1
    q = np.zeros(lq)
    r = np.array(a, dtype=np.float64)
    bottom = lq - top
    for i in range(bottom):
        q[i] = r[i] / b[0]
        r[i : i + lb] -= q[i] * b
    for i in range(top):
        k = lq - 1 - i
        q[k] = r[la - 1 - i] / b[-1]
        r[k : k + lb] -= q[k] * b
    return (q, alo - blo), (r[bottom : la - top], alo + bottom)


def _mul(a, alo, b, blo):
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0), 0
    return np.convolve(a, b), alo + blo


def _sub(a, alo, b, blo):
    if len(b) == 0:
        return np.array(a, dtype=np.float64), alo
    if len(a) == 0:
        return -np.asarray(b, dtype=np.float64), blo
    lo = min(alo, blo)
    hi = max(alo + len(a), blo + len(b))
    out = np.zeros(hi - lo)
    out[alo - lo : alo - lo + len(a)] += a
    out[blo - lo : blo - lo + len(b)] -= b
    return out, lo


def _column_op(m, col, other, q):
    """Column ``col`` −= q·column ``other`` of the 2×2 Laurent matrix m (a new matrix)."""
    m = [list(row) for row in m]
    for row in range(2):
        m[row][col] = _sub(*m[row][col], *_mul(*q, *m[row][other]))
    return m


def _polyphase(filt) -> list:
    f = np.asarray(filt, dtype=np.float64)
    # P0 takes the odd taps (they meet x[2n]), P1 the even taps; degree −i ↔ tap pair i.
    odd, even = f[1::2], f[0::2]
    return [(odd[::-1].copy(), 1 - len(odd)), (even[::-1].copy(), 1 - len(even))]


def _dominant(p):
    """The monomial (coefficient, degree) that p is up to rounding, or None."""
    c, lo = p
    if len(c) == 0:
        return None
    k = int(np.argmax(np.abs(c)))
    rest = np.delete(c, k)
    if rest.size and np.max(np.abs(rest)) > 1e-9 * abs(c[k]):
        return None
    return float(c[k]), lo + k


def _finish(m, steps):
    """Close a reduction whose top row has one zero entry; None if it does not close."""
    keep = 0 if len(m[0][1][0]) == 0 else 1  # column whose top entry is the monomial
    other = 1 - keep
    top = _dominant(m[0][keep])
    bottom = _dominant(m[1][other])
    if top is None or bottom is None:
        return None
    # Clear the bottom entry under the top monomial: column keep −= t·column other.
    rest = m[1][keep]
    final = list(steps)
    if len(rest[0]) and np.any(rest[0] != 0):
        t = (rest[0] / bottom[0], rest[1] - bottom[1])
        final.append((other, keep, t))
    # Row 0 (approx) reads channel keep, row 1 (detail) reads channel other.
    approx = Output(keep, top[1], top[0])
    detail = Output(other, bottom[1], bottom[0])
    return final, approx, detail


def _as_step(target, source, q, tiny) -> Step:
    c, lo = q
    keep = [i for i in range(len(c)) if abs(c[i]) > tiny]
    return Step(target, source, tuple(lo + i for i in keep), tuple(float(c[i]) for i in keep))


def _search(m, steps, worst, best):
    """Depth-first over quotient choices; best = [score, result] updated in place."""
    if worst >= best[0]:
        return
    a, b = m[0]
    if len(a[0]) == 0 or len(b[0]) == 0:
        done = _finish(m, steps)
        if done is None:
            return
        final, approx, detail = done
        score = max([worst] + [float(np.max(np.abs(q[0]))) for _, _, q in final[len(steps) :]])
        if score < best[0]:
            best[0], best[1] = score, done
        return
    options = []
    if len(a[0]) >= len(b[0]):
        options.append((0, 1))  # column 0 −= q·column 1: divide the top-left entry
    if len(b[0]) >= len(a[0]):
        options.append((1, 0))
    for col, other in options:
        num, den = m[0][col], m[0][other]
        lq = len(num[0]) - len(den[0]) + 1
        for top in range(lq + 1):
            q, rem = _divide(*num, *den, top)
            if not np.all(np.isfinite(q[0])):
                continue
            new = _column_op(m, col, other, q)
            new[0][col] = rem  # exact zeros where the division cancelled
            # Lifting step on the input: channel `other` += q·channel `col`.
            _search(new, steps + [(other, col, q)], max(worst, float(np.max(np.abs(q[0])))), best)


def _pywt_filters(name: str):
    try:
        w = pywt.Wavelet(name)
    except (ValueError, TypeError) as exc:
        raise WaveletError(
            f"unknown wavelet {name!r}: pywt knows e.g. 'db1'…'db38', 'sym2'…, 'coif1'… ({exc})"
        ) from None
    if not w.orthogonal:
        raise WaveletError(f"wavelet {name!r} is not orthogonal; use an orthogonal one (e.g. db5)")
    return np.asarray(w.dec_lo, dtype=np.float64), np.asarray(w.dec_hi, dtype=np.float64)


def _measure(prog: Program, lo, hi) -> float:
    rng = np.random.default_rng(12345)
    x = rng.standard_normal(512)
    ca, cd = prog.apply(x)
    n = len(x) // 2
    ref_a = np.convolve(x, lo)[1 : 2 * n : 2]
    ref_d = np.convolve(x, hi)[1 : 2 * n : 2]
    return float(max(np.max(np.abs(ca - ref_a)), np.max(np.abs(cd - ref_d))) / np.max(np.abs(x)))


def _filterbank(name: str, lo, hi) -> Program:
    (h0, h0lo), (h1, h1lo) = _polyphase(lo)
    (g0, g0lo), (g1, g1lo) = _polyphase(hi)

    def step(target, source, c, clo):
        return Step(target, source, tuple(range(clo, clo + len(c))), tuple(float(v) for v in c))

    steps = (step(2, 0, h0, h0lo), step(2, 1, h1, h1lo), step(3, 0, g0, g0lo), step(3, 1, g1, g1lo))
    biggest = max(max(abs(c) for c in s.coefs) for s in steps)
    prog = Program(name, "filterbank", 4, steps, Output(2, 0, 1.0), Output(3, 0, 1.0), biggest, 0.0)
    return _with_error(prog, lo, hi)


def _with_error(prog: Program, lo, hi) -> Program:
    return Program(**{**prog.__dict__, "error": _measure(prog, lo, hi)})


@functools.cache
def program(wavelet: str = "db5") -> Program:
    """The analysis program of ``wavelet``: its best lifting factorization, else the filter bank.

    Parameters
    ----------
    wavelet : str
        An orthogonal pywt wavelet name (db1–db10 are tested; db5 is the project default).

    Raises
    ------
    WaveletError
        pywt does not know the name, or the wavelet is not orthogonal.

    Notes
    -----
    The search takes milliseconds up to db20 and grows with the filter length (about a
    minute for db38); the result is cached per name for the life of the process.
    """
    lo, hi = _pywt_filters(wavelet)
    fallback = _filterbank(wavelet, lo, hi)
    m = [_polyphase(lo), _polyphase(hi)]
    best = [MAX_COEFFICIENT, None]
    _search(m, [], 0.0, best)
    if best[1] is None:
        return fallback
    final, approx, detail = best[1]
    # pywt's float64 filters are paraunitary only to ~1e-15, which leaves tiny taps in the
    # steps; keep the fewest that hold the deviation from pywt within TRIM_ERROR.
    for tiny in (1e-9, 1e-11, 1e-13, 1e-15, 0.0):
        steps = tuple(_as_step(t, s, q, tiny) for t, s, q in final)
        prog = _with_error(
            Program(wavelet, "lifting", 2, steps, approx, detail, float(best[0]), 0.0), lo, hi
        )
        if prog.error <= TRIM_ERROR:
            break
    if not math.isfinite(prog.error) or prog.error > MAX_ERROR:
        return fallback
    return prog
