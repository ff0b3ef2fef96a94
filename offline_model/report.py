"""Plots of a diagnostic study: band features per case (the paper's Figs. 6, 7 and 14), the
mesh stiffness over a revolution, the simulated signals, and how the ratios move over the
rig's operating grid.

Every function writes PNG files with matplotlib's Agg backend (no display needed) and returns
their paths.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from monitor.events import FEATURES  # noqa: E402

from .diagnostics import HEALTHY, Study, case_defects, resolved, thresholds  # noqa: E402
from .rig import load_rig  # noqa: E402
from .stiffness import mesh_stiffness  # noqa: E402

LABELS = {"peak": "X1 Peak", "p2p": "X2 Peak-to-Peak", "rms": "X3 RMS"}


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def feature_bars(study: Study, channel: str, out_dir: Path) -> list[Path]:
    """One grouped bar chart per feature: the value in every band for every case."""
    setup = study.channels[channel]
    cases = (HEALTHY, *study.cases)
    bands = setup.bands
    x = np.arange(len(bands))
    width = 0.8 / len(cases)
    paths = []
    for j, feat in enumerate(FEATURES):
        fig, ax = plt.subplots(figsize=(9, 4))
        for k, case in enumerate(cases):
            ax.bar(x + (k - (len(cases) - 1) / 2) * width, study.levels(channel, case)[:, j],
                   width, label=case)
        ax.set_xticks(x, [f"{b.name}\n{b.f_lo:g}–{b.f_hi:g}" for b in bands], fontsize=7)
        ax.set_yscale("log")
        ax.set_xlabel("band (Hz)")
        ax.set_ylabel(f"{LABELS[feat]} ({setup.units})")
        ax.set_title(f"{channel.upper()} {setup.fs:g} Hz, {study.settings.mode} bands: "
                     f"{LABELS[feat]} per band ({study.rig})")
        ax.legend(fontsize=8)
        ax.grid(axis="y", alpha=0.3, which="both")
        paths.append(_save(fig, out_dir / f"{channel}_{feat}_bands.png"))
    return paths


def ratio_bars(study: Study, channel: str, out_dir: Path) -> Path:
    """Ratio to healthy per band, one panel per feature, one bar per defect case."""
    setup = study.channels[channel]
    bands = setup.bands
    x = np.arange(len(bands))
    width = 0.8 / max(len(study.cases), 1)
    fig, axes = plt.subplots(len(FEATURES), 1, figsize=(9, 8), sharex=True)
    for j, (ax, feat) in enumerate(zip(axes, FEATURES, strict=True)):
        for k, case in enumerate(study.cases):
            ax.bar(x + (k - (len(study.cases) - 1) / 2) * width,
                   study.ratios(channel, case)[:, j], width, label=case)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_ylabel(f"{LABELS[feat]}\n/ healthy")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title(f"{channel.upper()}: ratio of each defect case to the healthy gear")
    axes[0].legend(fontsize=8, ncol=len(study.cases))
    axes[-1].set_xticks(x, [f"{b.name}\n{b.f_lo:g}–{b.f_hi:g}" for b in bands], fontsize=7)
    axes[-1].set_xlabel("band (Hz)")
    return _save(fig, out_dir / f"{channel}_ratios.png")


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
                    color="0.7" if case == HEALTHY else None)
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
        ax.plot(np.arange(x.size) / setup.fs * 1e3, x, lw=0.5)
        ax.set_ylabel(f"{case}\n({setup.units})", fontsize=8)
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
            watched = [(band.name, feature) in {(th.band, th.feature)
                                                for th in thresholds(at[s, mid], channel)}
                       for s in speeds]
            for s, y, w in zip(speeds, line, watched, strict=True):
                ax.plot(s, y, "o", color=c, mfc=c if w else "white")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_ylabel(f"{case}\n{LABELS[feature]} / healthy", fontsize=8)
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
    return paths
