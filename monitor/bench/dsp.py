"""Benchmark suite 'dsp': streaming DWT and channel pipeline against pywt, and real-time headroom.

All figures come from one white-noise signal, timed in this run:

- the streaming DWT alone and the pipeline (DWT + band features) in both band-signal modes, at
  block sizes 256, 4096 and 65536, as ratios of samples/s to a reference timed alongside
  (its rate is in the note): ``pywt.wavedec`` (L = 9) on the whole array, or for band signals
  ``wavedec`` + one ``waverec`` per band, the offline way to get them;
- a 2 MHz acoustic-emission channel and a 25.6 kHz vibration channel as multiples of real time
  (the share of one core they take is ``100 % / ratio``).
"""

from __future__ import annotations

import numpy as np
import pywt

from monitor.bench import Result, best_time
from monitor.dsp.dwt import StreamingDWT
from monitor.dsp.pipeline import ChannelPipeline

SUITE = "dsp"
WAVELET, LEVELS = "db5", 9
BLOCKS = (256, 4096, 65536)
TARGET_BLOCK = 4096  # block size the ratio targets apply to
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
    results = []

    def figure(name, fn, ref_name, target):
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
                note=f"reference {ref * ms:.4g} MS/s",
            )
        )

    for size in BLOCKS:
        blocks = [x[i : i + size] for i in range(0, n, size)]
        at_target = size == TARGET_BLOCK
        dwt = StreamingDWT(WAVELET, LEVELS)
        figure(
            f"streaming DWT L={LEVELS}, {size}-sample blocks",
            _stream(dwt.push, dwt.reset, blocks),
            dec,
            4.0 if at_target else None,
        )
        for mode, ref_name in (("coefficients", dec), ("reconstructed", rec)):
            p = ChannelPipeline(AE_FS, LEVELS, WAVELET, mode)
            figure(
                f"pipeline {mode} L={LEVELS}, {size}-sample blocks",
                _stream(p.push, p.reset, blocks),
                ref_name,
                3.0 if at_target else None,
            )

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
    return results
