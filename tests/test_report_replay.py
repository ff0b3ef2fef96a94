"""``gearwatch replay --report``: the features and limits a replay keeps, and the plots and
summary page written from them, read back."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drivers.replay import ReplaySource
from monitor.detection.profile import builtin_profile
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.runtime.featurelog import FeatureLog
from monitor.runtime.report import write_report
from monitor.runtime.validation import default_config, replay

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"


@pytest.fixture(scope="module")
def operating_replay(tmp_path_factory):
    """The recordings at other speeds and loads, each bin learning its own baseline."""
    manifest = REPLAY_DATA / "operating.toml"
    with ReplaySource(manifest) as src:  # with its tachometer and torque channels
        specs = src.channels
    cfg = default_config("builtin", specs, builtin_profile(), baseline_seconds=4.0,
                         state_dir=str(tmp_path_factory.mktemp("state")))
    features = FeatureLog()
    report = replay([manifest], cfg, features=features)
    return report, features, tmp_path_factory.mktemp("report")


def test_every_window_is_kept_with_the_limits_of_its_bin(operating_replay):
    report, features, _ = operating_replay
    t, values = features.series("vs")
    assert np.all(np.diff(t) > 0) and values.shape == (len(t), 7, 3)
    assert t[-1] == pytest.approx(report.recordings[-1].t_end, abs=0.2)  # to the end
    learned = [x for x in report.learning["vs"] if x.done]
    assert len(learned) >= 4  # one baseline per operating bin the rig held
    steps = features.limits["vs"]
    for x in learned:
        # the limits of a bin come into force where its baseline is complete
        armed = [(t, th) for t, th in steps if th is not None and th.bin.label == x.bin]
        assert armed and x.t_end <= armed[0][0] < x.t_end + 0.15  # the next operating point
        # learned within one recording, over the learning time
        r = next(r for r in report.recordings if r.file == x.file)
        assert r.t_start <= x.t_start < x.t_end <= r.t_end
        assert x.t_end - x.t_start == pytest.approx(4.0, abs=0.05) == x.seconds
    # where the rig moves between bins, nothing is judged
    assert any(th is None for t, th in steps if t > learned[0].t_end)
    # every band feature is armed: peak and p2p at the model's ratios, rms from the baseline
    armed = features.armed("vs")
    assert armed and {j for _, j in armed} == {0, 1, 2}


def test_report_plots_each_recording_and_summarises_the_scores(operating_replay):
    report, features, out = operating_replay
    paths = write_report(report, features, out, ["peak", "p2p"])
    index, plots = paths[0], paths[1:]
    assert index == out / "index.html" and len(plots) == len(report.recordings)
    page = index.read_text(encoding="utf-8")
    s = report.summary
    assert f"Detection rate <b>{s['detection_rate']:.0%}</b>" in page
    assert f"false alarms per hour\n<b>{s['false_alarms_per_hour']:.3g}</b>" in page
    # per hour judged, and where each bin's baseline was learned
    assert (f"{s['judged_hours']:.4f} h judged of {s['healthy_hours']:.4f} h of healthy gear"
            in page) and 0 < s["judged_hours"] < s["healthy_hours"]
    assert "vs: baseline of 1115 rpm, 1.26 N.m learned over 0.8–4.8 s of speed_075.npz" in page
    for r in report.recordings:
        assert Path(r.file).name in page
    assert "detected after" in page
    shown = re.findall(r'<img src="([^"]+)"', page)
    assert shown == [p.name for p in plots]
    for p in plots:
        with Image.open(p) as im:
            assert im.format == "PNG" and im.width > 1000 and im.height > 500
            pixels = np.asarray(im.convert("RGB"), dtype=np.int32).reshape(-1, 3)
        # the limits are drawn: alert orange and danger red, as in the rerun recording
        for colour in ((255, 165, 0), (220, 30, 30)):
            near = np.abs(pixels - colour).max(axis=1) < 60
            assert near.sum() > 500, (p.name, colour)


def test_the_log_thins_itself_past_its_size():
    bands = band_table(10_000.0, 2)
    log = FeatureLog(max_windows=100)
    for k in range(30):
        t = 0.1 * (np.arange(10) + 10 * k)
        v = np.ones((10, len(bands)))
        log.add("vs", FeatureBatch(t, v, v, v, bands))
    t, values = log.series("vs")
    assert 50 <= len(t) <= 100 and len(values) == len(t)
    assert t[0] == 0.0 and t[-1] > 28.0 and np.all(np.diff(t) > 0)  # the whole replay, thinner


def test_a_baseline_learned_over_a_defect_is_warned_about(tmp_path):
    manifest = tmp_path / "defect-first.toml"
    manifest.write_text(f"""
[[channels]]
column = "vs"
name = "vs"
kind = "vs"
units = "m/s^2"

[[recordings]]
file = "{REPLAY_DATA / 'tip_1mm.npz'}"
labels = {{ condition = "defect", defect = "tip", size = 0.001 }}
""")
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(manifest),
                           "--baseline-seconds", "4", "--gears", "none", "--report", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    warning = ("was learned over 1.9–5.9 s of tip_1mm.npz, labelled a defect from 0 s: "
               "that defect is its healthy reference, so it raises no alarm; put a healthy "
               "recording first")
    assert "vs: the baseline of 1487 rpm, mesh level 0.16" in proc.stderr
    assert warning in proc.stderr
    assert "MISSED" in proc.stdout
    assert f"report: {out / 'index.html'} (1 plots)" in proc.stdout
    page = (out / "index.html").read_text(encoding="utf-8")
    assert warning in page and "<b>missed</b>" in page
    assert (out / "00-tip_1mm-vs.png").is_file()


@pytest.fixture(scope="module")
def manifest_replay(tmp_path_factory):
    """The shipped recordings at the nominal point, the baseline learned on healthy.npz."""
    manifest = REPLAY_DATA / "manifest.toml"
    with ReplaySource(manifest) as src:
        specs = src.channels
    cfg = default_config("builtin", specs, builtin_profile(), baseline_seconds=4.0,
                         state_dir=str(tmp_path_factory.mktemp("state")))
    features = FeatureLog()
    report = replay([manifest], cfg, features=features)
    out = tmp_path_factory.mktemp("report")
    return report, features, write_report(report, features, out, ["peak", "p2p"])


def _figure(manifest_replay, name: str):
    from monitor.runtime.report import figure

    report, features, _ = manifest_replay
    r = next(r for r in report.recordings if r.file.endswith(name))
    return figure(report, features, r, "vs", ["peak", "p2p"])


def test_a_detected_recording_is_titled_with_what_happened(manifest_replay):
    import matplotlib.pyplot as plt

    fig = _figure(manifest_replay, "tip_1mm.npz")
    title = fig.texts[0].get_text()
    plt.close(fig)
    assert title.startswith("tip_1mm.npz, tip 1 mm, 1487 rpm")
    assert re.search(r"detected after [0-9.]+ s — \d+ alarms( \(\d+ by the CUSUM\))?; limits "
                     r"learned over 1\.9–5\.9 s of healthy\.npz$", title), title
    assert "never armed" not in title


def test_each_panel_has_its_units_baseline_limits_and_the_healthy_recording(manifest_replay):
    import matplotlib.pyplot as plt

    _, features, _ = manifest_replay
    assert features.units["vs"] == "m/s^2"
    for name, beside in (("tip_1mm.npz", True), ("healthy.npz", False)):
        fig = _figure(manifest_replay, name)
        panels = [ax for ax in fig.axes if ax.get_visible() and ax.get_title(loc="left")]
        assert panels
        for ax in panels:
            labels = {h.get_label() for h in ax.get_children()}
            assert ax.get_ylabel() == "m/s^2"
            assert "baseline: median ± 2 spreads" in labels
            assert {"alert limit (rise)", "danger limit (rise)", "alert limit (fall)",
                    "danger limit (fall)"} <= labels
            assert ("healthy.npz (healthy)" in labels) is beside, (name, ax.get_title())
        plt.close(fig)
