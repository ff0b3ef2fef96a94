"""Plots of a diagnostic study: band features per case (the paper's Figs. 6, 7 and 14), the
mesh stiffness over a revolution, the simulated signals, how the ratios move over the rig's
operating grid, which defect each band can detect, and where backlash and bearing clearance
act (`regimes_plot`).

Every case has one colour in every plot (`case_colour`); band labels are sized to fit at any
level count; a band a panel's feature does not monitor is shaded, and its label greyed when
no feature of it is monitored.
Every function writes PNG files with matplotlib's Agg backend (no display needed) and returns
their paths.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from monitor.dsp.bands import Band  # noqa: E402
from monitor.events import FEATURES  # noqa: E402

from .defects import CASES  # noqa: E402
from .diagnostics import (  # noqa: E402
    HEALTHY,
    Study,
    case_defects,
    detectable,
    envelope_margin,
    lower_ratios,
    resolved,
    thresholds,
)
from .rig import load_rig  # noqa: E402
from .stiffness import mesh_stiffness  # noqa: E402

LABELS = {"peak": "X1 Peak", "p2p": "X2 Peak-to-Peak", "rms": "X3 RMS"}
#: the shade of a band a feature does not monitor
UNMONITORED = "0.92"
_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
            "tab:pink", "tab:olive", "tab:cyan")


def case_colour(case: str) -> str:
    """The colour of ``case`` in every plot: grey for the healthy gear, then one per case of
    `offline_model.defects.CASES` in its order (other names after them, by name)."""
    if case == HEALTHY:
        return "0.45"
    known = [c for c in CASES if c != HEALTHY]
    i = known.index(case) if case in known else len(known) + sum(map(ord, case))
    return _PALETTE[i % len(_PALETTE)]


def _hz(f: float) -> str:
    """A band edge in few characters: ``781``, ``1.56k``, ``25k``, ``3.28M``."""
    for scale, unit in ((1e6, "M"), (1e3, "k")):
        if f >= scale:
            return f"{f / scale:.3g}{unit}"
    return f"{f:.3g}"


def band_labels(bands: Sequence[Band]) -> list[str]:
    """Tick labels ``"d6\\n781–1.56k"``: the name over its edges in Hz."""
    return [f"{b.name}\n{_hz(b.f_lo)}–{_hz(b.f_hi)}" for b in bands]


def _width(n_bands: int) -> float:
    """Figure width, inches, that leaves each band label its room."""
    return max(9.0, 0.9 * n_bands + 2.0)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def monitored(study: Study, channel: str) -> np.ndarray:
    """``(n_bands, 3)`` bool: the band features the study's thresholds monitor."""
    names = [b.name for b in study.channels[channel].bands]
    out = np.zeros((len(names), len(FEATURES)), dtype=bool)
    for t in thresholds(study, channel):
        out[names.index(t.band), FEATURES.index(t.feature)] = True
    return out


def _mark_unmonitored(ax, watched: np.ndarray, labelled: np.ndarray | None = None) -> None:
    """Shade the bands whose feature is not monitored (``watched`` False) and grey the tick
    labels of the bands ``labelled`` False (default: the shaded ones)."""
    for i, w in enumerate(watched):
        if not w:
            ax.axvspan(i - 0.5, i + 0.5, color=UNMONITORED, zorder=0, lw=0)
    labelled = watched if labelled is None else labelled
    for i, label in enumerate(ax.get_xticklabels()):
        if i < len(labelled) and not labelled[i]:
            label.set_color("0.55")


def _band_axis(ax, bands: Sequence[Band]) -> None:
    ax.set_xticks(np.arange(len(bands)), band_labels(bands), fontsize=7)
    ax.set_xlim(-0.5, len(bands) - 0.5)
    ax.set_xlabel("band (Hz)")


def feature_figure(study: Study, channel: str, feature: str):
    """The grouped bar chart of one feature: its value in every band for every case."""
    setup = study.channels[channel]
    cases = (HEALTHY, *study.cases)
    bands = setup.bands
    x = np.arange(len(bands))
    width = 0.8 / len(cases)
    j = FEATURES.index(feature)
    fig, ax = plt.subplots(figsize=(_width(len(bands)), 4))
    for k, case in enumerate(cases):
        ax.bar(x + (k - (len(cases) - 1) / 2) * width, study.levels(channel, case)[:, j],
               width, label=case, color=case_colour(case))
    _band_axis(ax, bands)
    _mark_unmonitored(ax, monitored(study, channel)[:, j])
    ax.set_yscale("log")
    ax.set_ylabel(f"{LABELS[feature]} ({setup.units})")
    ax.set_title(f"{channel.upper()} {setup.fs:g} Hz, {study.settings.mode} bands: "
                 f"{LABELS[feature]} per band ({study.rig})")
    handles = ax.get_legend_handles_labels()[0] + [Patch(color=UNMONITORED,
                                                         label="not monitored")]
    ax.legend(handles=handles, fontsize=8)
    ax.grid(axis="y", alpha=0.3, which="both")
    return fig


def feature_bars(study: Study, channel: str, out_dir: Path) -> list[Path]:
    """One grouped bar chart per feature (`feature_figure`)."""
    return [_save(feature_figure(study, channel, f), out_dir / f"{channel}_{f}_bands.png")
            for f in FEATURES]


def ratio_figure(study: Study, channel: str):
    """Ratio to healthy per band, one panel per feature, one bar per defect case; with an
    envelope, a whisker spans each ratio's range over the rig's uncertainty."""
    setup = study.channels[channel]
    bands = setup.bands
    x = np.arange(len(bands))
    width = 0.8 / max(len(study.cases), 1)
    watched = monitored(study, channel)
    env = study.envelope
    fig, axes = plt.subplots(len(FEATURES), 1, figsize=(_width(len(bands)), 8), sharex=True)
    for j, (ax, feat) in enumerate(zip(axes, FEATURES, strict=True)):
        for k, case in enumerate(study.cases):
            r = study.ratios(channel, case)[:, j]
            err = None
            if env is not None:
                err = np.abs(np.array([env.low[channel][case][:, j],
                                       env.high[channel][case][:, j]]) - r)
            ax.bar(x + (k - (len(study.cases) - 1) / 2) * width, r, width, label=case,
                   color=case_colour(case), yerr=err, ecolor="0.25", capsize=1.5,
                   error_kw={"lw": 0.7})
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_ylabel(f"{LABELS[feat]}\n/ healthy")
        ax.grid(axis="y", alpha=0.3)
        _band_axis(ax, bands)
        # a band's label is grey when no feature of it is monitored
        _mark_unmonitored(ax, watched[:, j], watched.any(axis=1))
        if ax is not axes[-1]:
            ax.set_xlabel("")
            ax.tick_params(labelbottom=False)
    span = "" if env is None else f", whiskers: range over {env.samples} rigs drawn"
    axes[0].set_title(f"{channel.upper()}: ratio of each defect case to the healthy gear"
                      f"{span}")
    handles = axes[0].get_legend_handles_labels()[0] + [Patch(color=UNMONITORED,
                                                              label="not monitored")]
    axes[0].legend(handles=handles, fontsize=8, ncol=len(study.cases) + 1)
    return fig


def ratio_bars(study: Study, channel: str, out_dir: Path) -> Path:
    """`ratio_figure` as ``<channel>_ratios.png``."""
    return _save(ratio_figure(study, channel), out_dir / f"{channel}_ratios.png")


def stiffness_plot(rig_path, cases, out_dir: Path) -> Path:
    """Mesh stiffness over one revolution of the driving gear, healthy and each case, with a
    close-up of the mesh periods where the defects act."""
    rig = load_rig(rig_path)
    fig, (full, zoom) = plt.subplots(2, 1, figsize=(9, 7))
    curves = {}
    for case in (HEALTHY, *cases):
        # 10 µm of roll resolves the shortest contact zone (117 µm at 2 mm tip removal)
        mesh = mesh_stiffness(rig.pair, case_defects(case), step=1e-5)
        keep = mesh.angles <= 2 * np.pi
        curves[case] = np.degrees(mesh.angles[keep]), mesh.k[keep]
    deg, healthy = curves[HEALTHY]
    worst = max((np.abs(k - healthy) for _, k in curves.values()), key=np.max)
    centre, pitch = deg[int(np.argmax(worst))], 360.0 / rig.pair.z1
    for ax in (full, zoom):
        for case, (a, k) in curves.items():
            ax.plot(a, k, lw=2.5 if case == HEALTHY else 1.0, label=case,
                    color="0.7" if case == HEALTHY else case_colour(case))
        ax.set_ylabel("mesh stiffness (N/m)")
        ax.grid(alpha=0.3)
    lo = min(max(0.0, centre - 2 * pitch), 360.0 - 4 * pitch)
    zoom.set_xlim(lo, lo + 4 * pitch)
    zoom.set_xlabel("rotation of the driving gear (°)")
    full.set_title(f"Mesh stiffness over a revolution ({rig.name})")
    zoom.set_title("the mesh periods of the defective tooth")
    full.legend(fontsize=8, ncol=len(curves))
    return _save(fig, out_dir / "mesh_stiffness.png")


def signal_plot(study: Study, channel: str, out_dir: Path) -> Path:
    """The start of the analysed signal of every case, one panel each, same scale."""
    setup = study.channels[channel]
    cases = (HEALTHY, *study.cases)
    fig, axes = plt.subplots(len(cases), 1, figsize=(9, 1.6 * len(cases) + 1), sharex=True,
                             sharey=True)
    axes = np.atleast_1d(axes)
    for ax, case in zip(axes, cases, strict=True):
        x = study.runs[case].signals[channel]
        ax.plot(np.arange(x.size) / setup.fs * 1e3, x, lw=0.5, color=case_colour(case))
        ax.set_ylabel(f"{case}\n({setup.units})", fontsize=8, color=case_colour(case))
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{channel.upper()} signal at {setup.fs:g} Hz")
    axes[-1].set_xlabel("time (ms)")
    return _save(fig, out_dir / f"{channel}_signal.png")


def grid_plot(study: Study, channel: str, out_dir: Path, feature: str = "peak") -> Path:
    """How the ratios to healthy move over the operating grid, one panel per defect case:
    each resolved band's ratio against speed at the middle load, the spread over the loads
    shaded and hollow markers where that point does not monitor it; below, the mesh
    harmonics against speed with the band edges they cross (dotted: where they cross)."""
    grid, setup = study.grid, study.channels[channel]
    j = FEATURES.index(feature)
    speeds = sorted({pt.operation.speed_rpm for pt in grid.points})
    loads = sorted({pt.operation.load_torque for pt in grid.points})
    mid = loads[len(loads) // 2]
    at = {(pt.operation.speed_rpm, pt.operation.load_torque): pt for pt in grid.points}
    shown = [i for i in range(len(setup.bands)) if resolved(study, channel)[i]]
    margin = envelope_margin(study, channel)
    fig, axes = plt.subplots(len(study.cases) + 1, 1, figsize=(9, 2.2 * len(study.cases) + 3),
                             sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, case in zip(axes, study.cases, strict=False):
        for k, i in enumerate(shown):
            band, c = setup.bands[i], colours[k % len(colours)]
            r = np.array([[at[s, t].ratios(channel, case)[i, j] for t in loads] for s in speeds])
            line = r[:, loads.index(mid)]
            ax.fill_between(speeds, r.min(axis=1), r.max(axis=1), color=c, alpha=0.15)
            ax.plot(speeds, line, color=c, label=f"{band.name} {band.f_lo:g}–{band.f_hi:g} Hz")
            watched = [(band.name, feature) in {
                (th.band, th.feature)
                for th in thresholds(at[s, mid], channel, margin=margin)} for s in speeds]
            for s, y, w in zip(speeds, line, watched, strict=True):
                ax.plot(s, y, "o", color=c, mfc=c if w else "white")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_ylabel(f"{case}\n{LABELS[feature]} / healthy", fontsize=8,
                      color=case_colour(case))
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{channel.upper()}: ratio to healthy over the operating grid "
                      f"(load {min(loads):g}–{max(loads):g} N·m shaded, line at {mid:g} N·m; "
                      "hollow: not monitored)", fontsize=9)
    axes[0].legend(fontsize=7, ncol=2)
    ax = axes[-1]
    op = study.operation
    n = np.linspace(min(speeds), max(speeds), 50)
    for k, style in zip(range(1, 5), ("-", "--", "-.", ":"), strict=True):
        ax.plot(n, k * op.z1 * n / 60.0, "k", ls=style, lw=1.2, label=f"{k} × mesh")
    lo, hi = 0.5 * op.z1 * min(speeds) / 60.0, 4.5 * op.z1 * max(speeds) / 60.0
    for b in setup.bands[:-1]:
        if lo < b.f_lo < hi:
            ax.axhline(b.f_lo, color="0.5", lw=0.8, ls="--")
            ax.text(min(speeds), b.f_lo * 1.03, f" {b.name} from {b.f_lo:g} Hz", fontsize=7,
                    ha="left", va="bottom", color="0.4")
    # speeds at which a mesh harmonic crosses a band edge
    crossings = {round(b.f_lo * 60.0 / (k * op.z1), 1) for b in setup.bands[:-1]
                 for k in range(1, 5) if min(speeds) < b.f_lo * 60.0 / (k * op.z1) < max(speeds)}
    for x in sorted(crossings):
        for a in axes:
            a.axvline(x, color="tab:red", lw=0.8, ls=":")
        ax.text(x, hi / 1.25, f" {x:g} rpm", fontsize=7, color="tab:red", va="top")
    ax.set_yscale("log")
    ax.set_ylim(lo, hi)
    ax.set_ylabel("frequency (Hz)")
    ax.set_xlabel("speed of the driving gear (rpm)")
    ax.legend(fontsize=7, ncol=4, loc="lower right")
    ax.grid(alpha=0.3)
    return _save(fig, out_dir / f"{channel}_grid.png")


def detectability_plot(study: Study, channel: str, out_dir: Path) -> Path:
    """Which monitored band feature each defect case reaches: a cell per case and band
    feature with the case's ratio and its alert ratio; green where the case's lower
    envelope reaches the alert (detectable over the rig's uncertainty), yellow where only its
    nominal ratio does, grey where neither."""
    limits = thresholds(study, channel)
    margin = envelope_margin(study, channel)
    low = detectable(study, channel, limits, margin)
    names = [b.name for b in study.channels[channel].bands]
    keys = [f"{t.band}.{t.feature}" for t in limits]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(keys) + 2.5),
                                    0.6 * len(study.cases) + 1.6))
    colour = np.ones((len(study.cases), max(len(keys), 1), 3))
    for r, case in enumerate(study.cases):
        nominal = study.ratios(channel, case)
        worst = lower_ratios(study, channel, case, margin)
        for k, t in enumerate(limits):
            at = (names.index(t.band), FEATURES.index(t.feature))
            hit = nominal[at] >= t.alert_ratio
            colour[r, k] = ((0.55, 0.85, 0.55) if keys[k] in low[case] else
                            (1.0, 0.88, 0.45) if hit else (0.85, 0.85, 0.85))
            text = f"×{nominal[at]:.2f}"
            if study.envelope is not None:
                text += f"\n≥×{worst[at]:.2f}"
            ax.text(k, r, text, ha="center", va="center", fontsize=7)
    ax.imshow(colour, aspect="auto")
    ax.set_xticks(range(len(keys)),
                  [f"{k}\nalert ×{t.alert_ratio:.2f}" for k, t in zip(keys, limits,
                                                                      strict=True)],
                  fontsize=7)
    ax.set_yticks(range(len(study.cases)), study.cases, fontsize=8)
    for label, case in zip(ax.get_yticklabels(), study.cases, strict=True):
        label.set_color(case_colour(case))
    ax.set_title(f"{channel.upper()}: detectable (green: over the rig's uncertainty, "
                 "yellow: at its nominal values only, grey: not)", fontsize=9)
    return _save(fig, out_dir / f"{channel}_detectability.png")


def regimes_plot(rows, path: str | Path) -> Path:
    """Share of time the flanks separate, the back flanks touch and a journal floats,
    against load (one line per case and speed) from `offline_model.regimes.sweep` rows."""
    shares = (("separated", "flanks separated"), ("back", "back flank in contact"),
              ("journal_free", "a journal inside its clearance"))
    fig, axes = plt.subplots(1, len(shares), figsize=(13, 4), sharex=True, sharey=True)
    speeds = sorted({r.speed_rpm for r in rows})
    styles = ("-", "--", ":", "-.")
    for ax, (key, title) in zip(axes, shares, strict=True):
        for (case, speed, backlash) in dict.fromkeys(
                (r.case, r.speed_rpm, r.backlash_um) for r in rows):
            pts = sorted((r.load_torque, getattr(r, key)) for r in rows
                         if (r.case, r.speed_rpm, r.backlash_um) == (case, speed, backlash))
            x, y = zip(*pts, strict=True)
            ax.plot(x, np.asarray(y) * 100, styles[speeds.index(speed) % len(styles)],
                    marker="o", ms=3, color=case_colour(case),
                    label=f"{case}, {speed:g} rpm, {backlash:g} µm")
        ax.set_xscale("log")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("load torque (N·m)")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("share of time (%)")
    axes[-1].legend(fontsize=6, loc="upper right")
    fig.suptitle("Where backlash and bearing clearance act (steady running, "
                 "speed-controlled drive)", fontsize=10)
    return _save(fig, Path(path))


def write_report(study: Study, out_dir: str | Path, rig_path=None) -> list[Path]:
    """Every plot of ``study`` into ``out_dir`` (created); the rig drives the stiffness plot."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [stiffness_plot(rig_path, study.cases, out)]
    for ch in study.channels:
        paths += feature_bars(study, ch, out)
        paths.append(ratio_bars(study, ch, out))
        paths.append(signal_plot(study, ch, out))
        if study.grid is not None and study.cases:
            paths.append(grid_plot(study, ch, out))
        if study.cases and study.channels[ch].predicted and thresholds(study, ch):
            paths.append(detectability_plot(study, ch, out))
    return paths
