"""Benchmark suite 'dsp': streaming DWT and channel pipeline against pywt, and real-time headroom.

All figures come from one white-noise signal, timed in this run:

- the machine's roofline: float64 multiply-adds per second on one core (`monitor.bench.roofline`),
  timed before and after the figures (the better of the two);
- the streaming DWT alone and the pipeline (DWT + band features) in both band-signal modes, at
  block sizes 256, 4096 and 65536, as ratios of samples/s to a reference timed alongside
  (its rate is in the note): ``pywt.wavedec`` (L = 9) on the whole array, or for band signals
  ``wavedec`` + one ``waverec`` per band, the offline way to get them; each reference runs
  once before any figure, so that all of them meet it in one state of the allocator. The
  streaming DWT is timed through ``push_flat`` (the coefficients into a reused buffer, as the
  pipeline takes them); ``push``, which returns a new array per level, once more at
  256-sample blocks;
- the streaming DWT's multiply-adds per second (those its lifting program needs) as a share of
  the roofline, in the notes and as a figure of its own at 4096-sample blocks;
- a 2 MHz acoustic-emission channel and a 25.6 kHz vibration channel as multiples of real time
  (the share of one core they take is ``100 % / ratio``).
"""

from __future__ import annotations

import numpy as np
import pywt

from monitor.bench import Result, best_time, roofline
from monitor.dsp.dwt import StreamingDWT
from monitor.dsp.pipeline import ChannelPipeline

SUITE = "dsp"
WAVELET, LEVELS = "db5", 9
BLOCKS = (256, 4096, 65536)
TARGET_BLOCK = 4096  # block size the ratio targets apply to
ROOFLINE_TARGET = 0.30  # share of the FMA roofline the streaming DWT should reach
AE_FS, VS_FS, VS_LEVELS = 2e6, 25_600.0, 6


def _stream(push, reset, blocks):
    def run():
        reset()
        for b in blocks:
            push(b)

    return run


def _rates(fn, ref, n, quick) -> tuple[float, float]:
    """Samples per second of ``fn`` and of ``ref`` over ``n`` samples each.

    The two are timed in alternating rounds, best of each kept, so that load from other
    processes that comes and goes during the run weighs on both alike.
    """
    t_fn = t_ref = float("inf")
    min_time = 0.01 if quick else 0.05
    for _ in range(2 if quick else 5):
        t_ref = min(t_ref, best_time(ref, repeat=1, min_time=min_time))
        t_fn = min(t_fn, best_time(fn, repeat=1, min_time=min_time))
    return n / t_fn, n / t_ref


def _wavedec_waverec(x):
    c = pywt.wavedec(x, WAVELET, mode="zero", level=LEVELS)
    for keep in range(len(c)):
        pywt.waverec(
            [a if i == keep else np.zeros_like(a) for i, a in enumerate(c)], WAVELET, mode="zero"
        )


def run(quick: bool = False) -> list[Result]:
    n = 2**18 if quick else 2**21
    x = np.random.default_rng(0).standard_normal(n)
    ms = 1e-6
    references = {
        "pywt.wavedec, whole array": lambda: pywt.wavedec(x, WAVELET, mode="zero", level=LEVELS),
        "pywt.wavedec + waverec per band": lambda: _wavedec_waverec(x),
    }
    dec, rec = references
    # pywt's speed depends on the allocator's state: glibc maps its large arrays afresh
    # (page faults on every call) until a larger one has been freed, so wavedec alone in a
    # fresh process ran at 48 MS/s here and at 115 MS/s once waverec had run. One call of
    # each reference first, so that every figure meets pywt in the same, faster, state.
    for ref in references.values():
        ref()
    results = []
    peak = roofline.fma_rate(quick)
    fmas = roofline.dwt_fmas_per_sample(StreamingDWT(WAVELET, LEVELS).program, LEVELS)
    shares = []  # (result, rate) of the figures whose share of the roofline is told

    def figure(name, fn, ref_name, target, note=""):
        rate, ref = _rates(fn, references[ref_name], n, quick)
        results.append(
            Result(
                SUITE,
                name,
                rate * ms,
                "MS/s",
                ref_name,
                rate / ref,
                target,
                note=f"reference {ref * ms:.4g} MS/s" + note,
            )
        )
        return results[-1], rate

    for size in BLOCKS:
        blocks = [x[i : i + size] for i in range(0, n, size)]
        at_target = size == TARGET_BLOCK
        dwt = StreamingDWT(WAVELET, LEVELS)
        shares.append(
            figure(
                f"streaming DWT L={LEVELS}, {size}-sample blocks",
                _stream(dwt.push_flat, dwt.reset, blocks),
                dec,
                5.0 if at_target else 2.0 if size == BLOCKS[0] else None,
                note="; push_flat",
            )
        )
        if size == BLOCKS[0]:
            figure(
                f"streaming DWT L={LEVELS}, {size}-sample blocks, push",
                _stream(dwt.push, dwt.reset, blocks),
                dec,
                None,
                note="; a new array per level and block",
            )
        for mode, ref_name in (("coefficients", dec), ("reconstructed", rec)):
            p = ChannelPipeline(AE_FS, LEVELS, WAVELET, mode)
            got = figure(
                f"pipeline {mode} L={LEVELS}, {size}-sample blocks",
                _stream(p.push, p.reset, blocks),
                ref_name,
                3.0 if at_target else None,
            )
            if mode == "coefficients":
                shares.append(got)

    blocks = [x[i : i + TARGET_BLOCK] for i in range(0, n, TARGET_BLOCK)]
    for label, fs, levels, mode, target in (
        ("2 MHz AE channel", AE_FS, LEVELS, "coefficients", 50.0),  # < 2 % of one core
        ("2 MHz AE channel", AE_FS, LEVELS, "reconstructed", 1.0),
        ("25.6 kHz VS channel", VS_FS, VS_LEVELS, "reconstructed", 1.0),
    ):
        p = ChannelPipeline(fs, levels, WAVELET, mode)
        fn = _stream(p.push, p.reset, blocks)
        rate = n / min(
            best_time(fn, repeat=1, min_time=0.01 if quick else 0.05)
            for _ in range(2 if quick else 5)
        )
        results.append(
            Result(
                SUITE,
                f"{label}, {mode} L={levels}, real-time headroom",
                100.0 * fs / rate,
                "% of a core",
                f"real time ({fs:g} S/s)",
                rate / fs,
                target,
                note=f"{TARGET_BLOCK}-sample blocks",
            )
        )
    # The better of two: load from other processes only ever lowers the roofline.
    peak = max(peak, roofline.fma_rate(quick))
    for r, rate in shares:
        r.note += f"; {100 * rate * fmas / peak:.3g} % of the FMA roofline"
    results.append(
        Result(SUITE, "FMA roofline, float64, one core", peak * 1e-9, "GFMA/s",
               note=f"the streaming DWT needs {fmas:.4g} multiply-adds per input sample: "
                    f"{peak / fmas * ms:.4g} MS/s at the roofline")
    )
    rate = next(rate for r, rate in shares
                if r.name == f"streaming DWT L={LEVELS}, {TARGET_BLOCK}-sample blocks")
    results.append(
        Result(SUITE, f"streaming DWT L={LEVELS}, {TARGET_BLOCK}-sample blocks, roofline",
               100 * rate * fmas / peak, "% of roofline", "the FMA roofline",
               rate * fmas / peak, ROOFLINE_TARGET,
               target_text=f"≥ {100 * ROOFLINE_TARGET:g} %",
               meaning="share of the FMA roofline (its multiply-adds per second ÷ the "
                       "machine's)")
    )
    return results
