"""``gearwatch replay`` on bare files: what the command line says of them, and its errors."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io.wavfile
import scipy.signal
from notices import errors

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"


def gearwatch(*args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "monitor", *args], capture_output=True,
                          text=True, timeout=300)
    proc.stderr = errors(proc.stderr)  # the same on a machine's first run as on later ones
    return proc


def vibration() -> tuple[np.ndarray, float]:
    """8 s of the model's paper rig with a 1 mm tip removal, m/s²."""
    with np.load(REPLAY_DATA / "tip_1mm.npz") as f:
        return f["vs"], float(f["fs"])


def test_a_mono_wav_without_sidecar_replays_once_its_channel_is_named(tmp_path):
    x, fs = vibration()
    wav = tmp_path / "run1.wav"
    scipy.io.wavfile.write(wav, int(fs), x.astype(np.float32))
    # its one channel, ch0, is none the built-in profile knows: watched without the model
    bare = gearwatch("replay", str(wav), "--baseline-seconds", "4")
    assert bare.returncode == 0, bare.stderr
    assert bare.stderr.startswith(
        "the built-in profile, the paper rig's model, knows no channel of this recording "
        "(ch0; it has vs, ae: --channel names them): every band is armed from the baseline "
        "alone, as with --profile baseline")
    assert "ch0: baseline of" in bare.stdout
    refused = gearwatch("replay", str(wav), "--profile", "builtin")
    assert refused.returncode == 2
    assert refused.stderr == (
        f"gearwatch: error: {wav}: none of the recording's channels, ch0 (vs), can be "
        "monitored: the profile monitors vs, ae; say what they are with --channel vs "
        "(NAME[:KIND[:UNITS]], one per channel in order) or in a sidecar: see 'Sidecars and "
        "manifests' in the README\n")
    named = gearwatch("replay", str(wav), "--channel", "vs:vs:m/s^2", "--baseline-seconds", "4")
    assert named.returncode == 0, named.stderr
    # the tip's sidebands stand out: the gear found, its TSA watched, the speed followed
    assert "30 teeth on a shaft at 24.78 Hz (1487 rpm)" in named.stderr
    assert "run1.wav" in named.stdout and "vs.tsa: baseline of 1487 rpm" in named.stdout
    plain = gearwatch("replay", str(wav), "--channel", "vs:vs:m/s^2", "--baseline-seconds", "4",
                      "--gears", "none")
    assert plain.returncode == 0, plain.stderr  # the profile's own mesh tracker, no search
    assert "vs: baseline of 1487 rpm, mesh level" in plain.stdout  # the load estimated too


def test_a_csv_without_rate_takes_fs_from_the_command_line(tmp_path):
    x, fs = vibration()
    csv = tmp_path / "run2.csv"
    np.savetxt(csv, x[:, None], delimiter=",", header="accel", comments="")
    no_rate = gearwatch("replay", str(csv), "--channel", "vs")
    assert no_rate.returncode == 2
    assert "no sample rate in the file; give it with --fs HZ" in no_rate.stderr
    assert "'Sidecars and manifests' in the README" in no_rate.stderr
    ok = gearwatch("replay", str(csv), "--fs", str(fs), "--channel", "vs", "--json", "-")
    assert ok.returncode == 0, ok.stderr
    assert '"file": "' + str(csv) in ok.stdout
    assert '"operating": "1487 rpm' in ok.stdout  # the speed of the gear found


def test_the_spectraquest_pair_replays_alike_as_text_gzipped_csv_and_wav(tmp_path,
                                                                          shared_data):
    # the data set ships as text (OpenEI: columns of numbers split by blanks, no header and
    # no rate; a copy on GitHub: gzipped CSV with a header): the same samples, the same run
    folder = shared_data / "spectraquest-gfd"
    if not (folder / "gfd_broken_30hz_load90_a1.wav").exists():
        pytest.skip(f"{folder} is not here")
    runs = {}
    for form in ("wav", "txt", "csv.gz"):
        files = []
        for state in ("healthy", "broken"):
            wav = folder / f"gfd_{state}_30hz_load90_a1.wav"
            if form == "wav":
                files.append(str(wav))
                continue
            x = scipy.io.wavfile.read(wav)[1].astype(np.float64)  # exact in 17 digits
            path = tmp_path / f"{state[0]}30hz90.{form}"
            if form == "txt":
                np.savetxt(path, x[:, None], fmt="%.17g")
            else:
                np.savetxt(path, x[:, None], fmt="%.17g", header="a1", comments="")
            files.append(str(path))
        rate = [] if form == "wav" else ["--fs", "12800"]
        run = gearwatch("replay", *files, *rate, "--channel", "a1:vs", "--profile", "baseline",
                        "--baseline-seconds", "4", "--json", "-")
        assert run.returncode == 0, run.stderr
        runs[form] = [(r["alarms"], r["false_alarms"], r["sensors"]) for r in
                      json.loads(run.stdout)["recordings"]]
    healthy, broken = runs["wav"]
    assert healthy[0] == 0 and broken[0] > 0  # the break raises alarms, the healthy half none
    assert runs["txt"] == runs["csv.gz"] == runs["wav"]


def test_channel_mistakes_are_one_line(tmp_path):
    csv = tmp_path / "run3.csv"
    csv.write_text("# fs = 1000\na\n" + "0.5\n" * 2000)
    for spec in ("vs:accel", ":vs", "vs:vs:V:extra"):
        proc = gearwatch("replay", str(csv), "--channel", spec)
        assert proc.returncode == 2, spec
        assert proc.stderr.startswith("gearwatch: error: key '--channel': expected "
                                      "NAME[:KIND[:UNITS]] with KIND one of vs, ae, tacho, load")
    extra = gearwatch("replay", str(csv), "--channel", "vs", "--channel", "tacho:tacho")
    assert extra.returncode == 2
    assert extra.stderr == (f"gearwatch: error: key '--channel': 2 given, but {csv} has 1 "
                            "channel (a): give one --channel for each of the file's channels, "
                            "in order\n")


def two_recordings(folder: Path) -> Path:
    """A manifest of the shipped healthy recording, then the 1 mm tip named "broken tooth"."""
    path = folder / "two.toml"
    path.write_text(
        '[[channels]]\ncolumn = "vs"\nname = "vs"\nkind = "vs"\nunits = "m/s^2"\n'
        f'[[recordings]]\nfile = "{(REPLAY_DATA / "healthy.npz").as_posix()}"\n'
        'labels = { condition = "healthy" }\n'
        f'[[recordings]]\nfile = "{(REPLAY_DATA / "tip_1mm.npz").as_posix()}"\n'
        'labels = { condition = "defect", defect = "broken tooth" }\n', encoding="utf-8")
    return path


def test_the_output_says_where_the_baseline_was_learned_and_how_long_was_judged(tmp_path):
    proc = gearwatch("replay", str(two_recordings(tmp_path)), "--baseline-seconds", "3")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[1].startswith("tip_1mm.npz") and "broken tooth, 1487 rpm" in lines[1]
    assert "detected after" in lines[1]
    # the bin: the speed and the load, both from the mesh line
    assert "vs: baseline of 1487 rpm, mesh level 0.166 learned over 1.9–4.9 s of healthy.npz" \
        in lines
    # judged: the 3 s of healthy.npz after its baseline, not the 3 s learning or the settling
    assert lines[-1].startswith("detection rate 100%, false alarms per hour 0 (0 in 3.0 s "
                                "judged of 8.0 s of healthy gear)")


def test_a_first_recording_shorter_than_the_learning_time_is_said_so(tmp_path):
    manifest = str(two_recordings(tmp_path))
    short = gearwatch("replay", manifest, "--baseline-seconds", "8")
    assert short.returncode == 0, short.stderr
    assert ("vs: no baseline of 1487 rpm, mesh level 0.166 learned: healthy.npz ended after "
            "6.0 s of steady, healthy windows (over 1.9–7.9 s of healthy.npz), less than "
            "--baseline-seconds 8; 6 s or less would learn it") in short.stdout
    assert not [line for line in short.stdout.splitlines() if line.startswith("vs: baseline")]
    assert ("vs: nothing was judged: no baseline was complete within its recording (above); "
            "--baseline-seconds sets the time") in short.stdout
    enough = gearwatch("replay", manifest, "--baseline-seconds", "6")  # as it suggests
    assert ("vs: baseline of 1487 rpm, mesh level 0.166 learned over 1.9–7.9 s of healthy.npz"
            in enough.stdout)


def test_under_learn_on_command_the_replay_says_nothing_gave_the_command(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "bench"\n[thresholds]\nprofile = "baseline"\n'
                      '[operating]\nlearn = "command"\n[sources.rec]\ndriver = "replay"\n'
                      '[channels.vs]\nsource = "rec"\n')
    proc = gearwatch("replay", str(two_recordings(tmp_path)), "--config", str(config),
                     "--baseline-seconds", "4")
    assert proc.returncode == 0, proc.stderr
    assert (f'vs: nothing was judged: with learn = "command" ([operating] of {config}) a bin '
            "learns its baseline only when an operator commands it, which a replay does not "
            'do; set learn = "auto" there to learn each bin over its first 4 s') in proc.stdout
    assert "less" not in proc.stdout  # not the length of the recordings


def test_learning_time_and_rate_mistakes_name_the_option():
    manifest = str(REPLAY_DATA / "manifest.toml")
    for args, message in (
            (["--baseline-seconds", "0"], "expected a number of seconds > 0, got 0"),
            (["--baseline-seconds", "nan"], "expected a number of seconds > 0, got nan"),
            (["--baseline-seconds", "0.1"],
             "expected at least the feature window of channel 'vs', 0.2 s, got 0.1"),
            (["--baseline-seconds", "1e9"], "expected a number in (0, 2.592e+06)"),
            (["--fs", "0"], "expected a sampling rate in [0.001, 1e+09] Hz, got 0")):
        proc = gearwatch("replay", manifest, *args)
        assert proc.returncode == 2, args
        key = args[0]
        assert proc.stderr.startswith(f"gearwatch: error: key '{key}': {message}"), proc.stderr
        assert proc.stderr.count("\n") == 1


def test_a_profile_that_does_not_fit_the_recording_is_named_with_what_to_give(tmp_path):
    csv = tmp_path / "slow.csv"
    csv.write_text("# fs = 1000\na\n" + "0.5\n" * 2000)
    named = gearwatch("replay", str(csv), "--channel", "vs", "--profile", "builtin",
                      "--baseline-seconds", "1")
    assert named.returncode == 2
    assert named.stderr == (
        f"gearwatch: error: {csv}: channel 'vs': the mesh line up to 855 Hz lies above 0.45 "
        "of the sampling rate 1000 Hz; the built-in profile does not fit this recording: give "
        "--profile baseline (no model) or a profile made for it ('gearwatch model thresholds "
        "--channel NAME:FS:LEVELS')\n")
    flat = gearwatch("replay", str(csv), "--channel", "vs", "--profile", "baseline",
                     "--baseline-seconds", "1")
    assert flat.returncode == 0, flat.stderr
    assert ("vs: nothing was judged: no steady, healthy window came to learn a baseline from: "
            "the sensor was faulty (flatline)") in flat.stdout
    # asked for no profile, the replay watches it without the model, and says why
    plain = gearwatch("replay", str(csv), "--channel", "vs", "--baseline-seconds", "1")
    assert plain.returncode == 0, plain.stderr
    assert plain.stderr.startswith(
        "the built-in profile, the paper rig's model, is for vs at 10000 Hz, not the 1000 Hz "
        "of this recording: every band is armed from the baseline alone, as with --profile "
        "baseline (a model's profile for this rig: gearwatch model thresholds --channel "
        "NAME:FS:LEVELS)\n")
    assert plain.stdout == flat.stdout
    # and so a recording whose channels the model does not know
    other = tmp_path / "a1.csv"
    other.write_text("# fs = 1000\na1\n" + "0.5\n" * 2000)
    named = gearwatch("replay", str(other), "--channel", "a1:vs", "--baseline-seconds", "1")
    assert named.returncode == 0, named.stderr
    assert ("the built-in profile, the paper rig's model, knows no channel of this recording "
            "(a1; it has vs, ae: --channel names them)") in named.stderr


def test_a_baseline_kept_from_an_earlier_replay_is_named_as_such(tmp_path):
    manifest, state = str(two_recordings(tmp_path)), tmp_path / "state"
    first = gearwatch("replay", manifest, "--baseline-seconds", "3", "--state-dir", str(state))
    assert ("vs: baseline of 1487 rpm, mesh level 0.166 learned over 1.9–4.9 s of healthy.npz"
            in first.stdout)
    again = gearwatch("replay", manifest, "--baseline-seconds", "3", "--state-dir", str(state))
    assert again.returncode == 0, again.stderr
    assert (f"vs: baseline of 1487 rpm, mesh level 0.166 from {state / 'baseline-vs.json'}, "
            "learned before this replay") in again.stdout and "learned over" not in again.stdout
    # judged from the first steady window on: no learning this time
    assert "(0 in 5.9 s judged of 8.0 s of healthy gear)" in again.stdout


def test_a_short_baseline_is_a_note_while_the_cusum_watches_and_a_warning_without(tmp_path):
    import gearsignal as gs

    # a gearbox that scatters more from window to window than the model's paper rig
    healthy = str(gs.write_recording(gs.generate(gs.GearboxParams(), 10.0, seed=1),
                                     tmp_path / "healthy.npz", {"condition": "healthy"}))
    watched = gearwatch("-v", "replay", healthy, "--baseline-seconds", "4")
    assert watched.returncode == 0, watched.stderr
    assert " WARNING " not in watched.stderr, watched.stderr
    note = next(line for line in watched.stderr.splitlines() if "widened for a short" in line)
    assert " INFO " in note and "the CUSUM sees them, over several windows" in note
    assert re.search(r"a baseline of \d+ s or more \(thresholds.baseline_seconds\)", note)
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "bench"\n[detector]\ncusum = false\n'
                      '[sources.rec]\ndriver = "replay"\n[channels.vs]\nsource = "rec"\n')
    alone = gearwatch("replay", healthy, "--config", str(config), "--baseline-seconds", "4")
    assert alone.returncode == 0, alone.stderr
    warned = [line for line in alone.stderr.splitlines() if " WARNING " in line]
    assert warned and all("nothing sees them (detector.cusum = true would)" in w
                          for w in warned), alone.stderr


def test_a_rate_given_with_fs_is_named_as_the_option(tmp_path):
    csv = tmp_path / "run3.csv"
    csv.write_text("a\n" + "0.5\n" * 6000)
    other = gearwatch("replay", str(csv), "--channel", "vs", "--fs", "5000", "--profile",
                      "builtin")
    assert other.returncode == 2
    assert other.stderr.startswith(f"gearwatch: error: {csv}: channel 'vs' at --fs 5000: the "
                                   "profile's sampling rate (Hz) is 10000.0")
    plain = gearwatch("replay", str(csv), "--channel", "vs", "--fs", "5000")  # no profile
    assert plain.returncode == 0, plain.stderr
    assert plain.stderr.startswith("the built-in profile, the paper rig's model, is for vs at "
                                   "10000 Hz, not the 5000 Hz of this recording")
    recorded = gearwatch("replay", str(REPLAY_DATA / "healthy.npz"), "--fs", "5000")
    assert recorded.returncode == 2
    assert recorded.stderr.endswith("the file says fs = 10000 Hz but 5000 Hz was given (--fs, "
                                    "or the replay source's fs option)\n")


def test_gears_add_each_vibration_channels_order_channel(tmp_path):
    import gearsignal as gs

    p = gs.GearboxParams()
    sig = gs.generate(p, 36.0, faults=[gs.ToothFault(24.0, 3.0)], seed=4)
    path = gs.write_recording(sig, tmp_path / "impacts.npz",
                              {"condition": "defect", "defect": "tip", "onset": 24.0})
    run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "20",
                    "--gears", "30:47", "--rpm", "1487", "--json", "-")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert [x["done"] for x in report["learning"]["vs.tsa"]] == [True]
    tsa = [a for a in report["alarms"] if a["channel"] == "vs.tsa" and a["level"] == "alert"]
    assert tsa and min(a["t"] for a in tsa) > 24.0  # the impacts, seen in the TSA


def test_a_replay_without_gear_data_finds_the_mesh_and_watches_its_tsa(tmp_path):
    import gearsignal as gs

    p = gs.GearboxParams()  # one 30/47 stage, the input at 1487 rpm
    sig = gs.generate(p, 36.0, faults=[gs.ToothFault(24.0, 3.0)], seed=4)
    path = gs.write_recording(sig, tmp_path / "impacts.npz",
                              {"condition": "defect", "defect": "tip", "onset": 24.0})
    run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "20",
                    "--json", "-")
    assert run.returncode == 0, run.stderr
    found = re.search(r"vs: a gear mesh at ([\d.]+) Hz in the first 8 s of impacts.npz, 30 "
                      r"teeth on a shaft at ([\d.]+) Hz", run.stderr)
    assert found, run.stderr
    mesh, shaft = map(float, found.groups())
    assert mesh == pytest.approx(30 * 1487 / 60, rel=2e-3)
    assert shaft == pytest.approx(1487 / 60, rel=2e-3)
    report = json.loads(run.stdout)
    assert [x["done"] for x in report["learning"]["vs.tsa"]] == [True]
    tsa = [a for a in report["alarms"] if a["channel"] == "vs.tsa" and a["level"] == "alert"]
    assert tsa and min(a["t"] for a in tsa) > 24.0  # the impacts, seen in the TSA
    plain = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "20",
                      "--gears", "none", "--json", "-")
    assert plain.returncode == 0 and "gear mesh" not in plain.stderr, plain.stderr
    assert list(json.loads(plain.stdout)["learning"]) == ["vs"]


def test_the_found_gears_tsa_is_as_short_as_the_learned_span_needs():
    from monitor.cli.replay import found_gears
    from monitor.dsp.mesh_search import Mesh

    pinion = Mesh(32, 29.62, 947.8, 30.0, 8.0, 4.0)  # the SpectraQuest input: 118 turns in 4 s
    assert found_gears(pinion, 4.0) == {"stages": [[32, 32]], "nominal_rpm": 60 * 29.62,
                                        "average": 4, "revolutions": 2, "harmonics": 3}
    assert found_gears(pinion, 60.0)["average"] == 20  # the default TSA's, at most
    assert found_gears(pinion._replace(shaft_hz=9.18), 4.0) is None  # 37 turns: too few


def test_a_replay_says_when_the_found_shaft_turns_too_few_times_to_learn(tmp_path):
    import gearsignal as gs

    params = gs.GearboxParams(stages=((41, 67), (19, 53)), nominal_rpm=900.0, fs=20_000.0)
    path = gs.write_recording(gs.generate(params, 6.0, seed=0), tmp_path / "slow.npz",
                              {"condition": "healthy"})
    run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "4",
                    "--json", "-")
    assert run.returncode == 0, run.stderr
    assert ("19 teeth on a shaft at 9.18 Hz, but the 4 s learned hold 37 revolutions, too few "
            "TSAs of 4 for a baseline (20): the bands alone are watched (a --baseline-seconds "
            "of 9 or more: the TSA too)") in run.stderr
    assert list(json.loads(run.stdout)["learning"]) == ["vs"]


def test_a_channel_without_the_mesh_line_says_why_its_tsa_judged_nothing(tmp_path):
    import gearsignal as gs

    sig = gs.generate(gs.GearboxParams(), 8.0, seed=1)
    path = tmp_path / "two.npz"  # the gearbox's accelerometer, and one that hears only noise
    np.savez(path, gear=sig.vs, noise=np.random.default_rng(0).standard_normal(sig.vs.size),
             fs=np.float64(sig.fs))
    run = gearwatch("replay", str(path), "--channel", "gear:vs", "--channel", "noise:vs",
                    "--profile", "baseline", "--baseline-seconds", "4")
    assert run.returncode == 0, run.stderr
    assert "gear: a gear mesh at" in run.stderr
    assert ("noise.tsa: nothing was judged: its TSA had no revolution to average: noise showed "
            "no mesh line to take the shaft's angle from") in run.stdout
    # its bin: the speed followed by the spectrum's lines, around the found shaft's
    assert re.search(r"gear\.tsa: baseline of 14\d\d rpm learned over", run.stdout), run.stdout


def test_a_replay_into_a_kept_state_folder_takes_the_gear_found_by_the_first(tmp_path):
    """Learn on a healthy recording, then replay a faulty one of the same gearbox into the
    same state folder: the second finds its shaft a little faster, but takes the gear (its
    TSA's revolutions, the speed bins' nominal) the baselines were learned with."""
    import gearsignal as gs

    p = dataclasses.replace(gs.GearboxParams(), stages=((23, 61),), nominal_rpm=1800.0,
                            fs=12800.0)
    healthy = gs.write_recording(gs.generate(p, 12.0, seed=1), tmp_path / "healthy.npz",
                                 {"condition": "healthy"})
    faulty = gs.write_recording(gs.generate(p, 12.0, faults=[gs.ToothFault(4.0, 1.0)], seed=2),
                                tmp_path / "faulty.npz",
                                {"condition": "defect", "defect": "tip", "onset": 4.0})
    state = tmp_path / "state"
    first = gearwatch("replay", str(healthy), "--profile", "baseline", "--baseline-seconds",
                      "8", "--state-dir", str(state))
    assert first.returncode == 0, first.stderr
    kept = json.loads((state / "found-gear.json").read_text())
    assert kept["gears"]["stages"] == [[23, 23]] and (state / "speed-reference.json").exists()
    second = gearwatch("replay", str(faulty), "--profile", "baseline", "--state-dir",
                       str(state), "--json", "-")
    assert second.returncode == 0, second.stderr
    assert "the gear found by the replay that learned the baselines" in second.stderr
    assert "against the reference kept with those baselines" in second.stderr
    (rec,) = json.loads(second.stdout)["recordings"]
    assert rec["detected"] and rec["delay"] <= 3.0, rec
    (state / "found-gear.json").write_text('{"channel": "vs"')  # damaged
    broken = gearwatch("replay", str(faulty), "--profile", "baseline", "--state-dir",
                       str(state))
    assert broken.returncode == 2 and "found-gear.json" in broken.stderr
    assert "Traceback" not in broken.stderr


def test_a_replay_of_several_sensors_says_which_found_the_defect(tmp_path):
    import gearsignal as gs

    sig = gs.generate(gs.GearboxParams(), 16.0, faults=[gs.ToothFault(8.0, 3.0)], seed=2)
    path = tmp_path / "two.npz"  # the gearbox's accelerometer, and one that hears only noise
    np.savez(path, gear=sig.vs, noise=np.random.default_rng(0).standard_normal(sig.vs.size),
             fs=np.float64(sig.fs))
    Path(f"{path}.toml").write_text(
        '[labels]\ncondition = "defect"\ndefect = "tip"\nonset = 8.0\n', encoding="utf-8")
    run = gearwatch("replay", str(path), "--channel", "gear:vs", "--channel", "noise:vs",
                    "--profile", "baseline", "--baseline-seconds", "4", "--json", "-")
    assert run.returncode == 0, run.stderr
    (rec,) = json.loads(run.stdout)["recordings"]
    gear, noise = rec["sensors"]["gear"], rec["sensors"]["noise"]
    assert gear["detected"] and gear["delay"] < 3.0 and gear["false_alarms"] == 0
    assert noise["detected"] is False and noise["alarms"] == 0
    assert rec["alarms"] == gear["alarms"] + noise["alarms"]  # the TSA's are its sensor's
    text = gearwatch("replay", str(path), "--channel", "gear:vs", "--channel", "noise:vs",
                     "--profile", "baseline", "--baseline-seconds", "4")
    assert f"  per sensor: gear {gear['delay']:.2f} s · noise missed\n" in text.stdout


def test_a_replay_says_when_no_gear_mesh_stands_out(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "noise.npz"
    np.savez(path, vs=rng.standard_normal(60_000), fs=np.float64(10_000.0))
    run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "2",
                    "--json", "-")
    assert run.returncode == 0, run.stderr
    assert ("no gear mesh stands out in the first 2 s of noise.npz: the bands alone are "
            "watched") in run.stderr
    assert "no lines in its spectrum to follow the speed by" in run.stderr
    assert list(json.loads(run.stdout)["learning"]) == ["vs"]


def test_gear_mistakes_name_the_option():
    wav = str(REPLAY_DATA / "healthy.npz")
    for args, message in ((["--gears", "30"], "key '--gears': expected the teeth of each "
                                              "stage as DRIVING:DRIVEN"),
                          (["--gears", "30:0"], "key '--gears'"),
                          (["--gears", "none", "--rpm", "1487"], "key '--rpm': a nominal "
                                                                 "speed is for the gear train: "
                                                                 "give it with --gears "
                                                                 "Z:Z[,Z:Z]"),
                          (["--rpm", "1487"], "key '--rpm': --gears auto (the default without "
                                              "--config) takes the speed from the recording"),
                          (["--gears", "auto", "--rpm", "1487"], "key '--rpm': --gears auto "
                                                                 "(the default without "
                                                                 "--config) takes the speed"),
                          (["--gears", "30:30", "--rpm", "-5"], "key '--rpm': expected a "
                                                               "speed in rpm > 0"),
                          # one TSA of 20 turns at 1487 rpm is 0.81 s: 2 s hold two
                          (["--gears", "30:47", "--rpm", "1487", "--baseline-seconds", "2"],
                           "key '--baseline-seconds': the TSA of channel 'vs' (20 "
                           "revolutions, 0.807 s at 1487 rpm) needs a learning time of 4 TSAs "
                           "that share no revolution")):
        run = gearwatch("replay", wav, *args)
        assert run.returncode == 2 and message in run.stderr, (args, run.stderr)


def test_a_gearbox_nobody_described_keeps_quiet_through_load_steps(tmp_path):
    """A 23:61 gearbox at 1800 rpm, no tacho, no load channel, no model: the replay takes the
    bands' common factor for the load, so steps of +20 % and −20 % raise nothing, and a
    tooth's impacts after them are found within 3 s."""
    import gearsignal as gs

    p = dataclasses.replace(gs.GearboxParams(), stages=((23, 61),), nominal_rpm=1800.0,
                            fs=12800.0)
    load = [gs.Change(14.0, 1.2, ramp=0.2), gs.Change(22.0, 0.8, ramp=0.2),
            gs.Change(30.0, 1.0, ramp=0.2)]
    runs = {"healthy": ([], {"condition": "healthy"}),
            "impacts": ([gs.ToothFault(36.0, 1.0)],
                        {"condition": "defect", "defect": "tip", "onset": 36.0})}
    for name, (faults, labels) in runs.items():
        sig = gs.generate(p, 44.0, load=load, faults=faults, seed=3)
        path = gs.write_recording(sig, tmp_path / f"{name}.npz", labels)
        run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "8",
                        "--json", "-")
        assert run.returncode == 0, run.stderr
        shaft = re.search(r"23 teeth on a shaft at ([\d.]+) Hz", run.stderr)
        assert shaft and float(shaft.group(1)) == pytest.approx(30.0, rel=2e-3), run.stderr
        (rec,) = json.loads(run.stdout)["recordings"]
        if name == "healthy":
            assert rec["alarms"] == 0, run.stdout
        else:
            assert rec["false_alarms"] == 0 and rec["delay"] <= 3.0, rec


def test_a_gearbox_nobody_described_keeps_quiet_through_a_speed_ramp(tmp_path):
    """The same gearbox down to 0.7 × speed and back, no tacho: the replay bins the speed by
    the lines of the spectrum, so the ramp raises nothing (the slow bin is not learned, so
    not judged), and a tooth's impacts once back at speed are found within 3 s."""
    import gearsignal as gs

    p = dataclasses.replace(gs.GearboxParams(), stages=((23, 61),), nominal_rpm=1800.0,
                            fs=12800.0)
    speed = [gs.Change(12.0, 0.7, ramp=6.0), gs.Change(24.0, 1.0, ramp=6.0)]
    sig = gs.generate(p, 40.0, speed=speed, faults=[gs.ToothFault(34.0, 1.0)], seed=3)
    path = gs.write_recording(sig, tmp_path / "ramp.npz",
                              {"condition": "defect", "defect": "tip", "onset": 34.0})
    run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "8",
                    "--json", "-")
    assert run.returncode == 0, run.stderr
    assert "followed by the lines of its spectrum" in run.stderr
    (rec,) = json.loads(run.stdout)["recordings"]
    assert rec["false_alarms"] == 0 and rec["delay"] <= 3.0, rec


def few_band_gear(path: Path, load: float = 1.0, lift: int | None = None) -> Path:
    """40 s of a 41-tooth pinion at 3000 rpm sampled at 20 kHz, labelled: its mesh (2050
    Hz, harmonics 0.3 and 0.1, modulated 5 % at the shaft speed) fills two of the eight
    bands, the rest is noise and a resonance at 8 kHz; from 20 s on the load is ``load`` ×
    (the mesh grows with it, the resonance as its square root) or band ``lift`` grown 15 %."""
    import gearsignal as gs

    fs, n = 20_000.0, 800_000
    t = np.arange(n) / fs
    rng = np.random.default_rng(5)
    torque = np.where(t < 20.0, 1.0, load)
    theta = 2 * np.pi * 50.0 * t
    x = sum(a * torque * (1 + 0.05 * np.cos(theta)) * np.cos(41 * h * theta + h)
            for h, a in ((1, 1.0), (2, 0.3), (3, 0.1)))
    b, a = scipy.signal.iirpeak(8000.0, 15.0, fs)
    x = x + 1.8 * scipy.signal.lfilter(b, a, np.sqrt(torque) * rng.standard_normal(n))
    x = x + 0.05 * rng.standard_normal(n)
    labels = 'condition = "healthy"'
    if lift is not None:
        x = gs.lift_band(x, fs, lift, 1.15, 20.0)
        labels = 'condition = "defect", defect = "band lift", onset = 20.0'
    np.savez(path, vs=x.astype(np.float32), fs=np.float64(fs))
    Path(f"{path}.toml").write_text(f'labels = {{ {labels} }}\n\n[[channels]]\ncolumn = "vs"\n'
                                    'name = "vs"\nkind = "vs"\nunits = "m/s^2"\n')
    return path


@pytest.mark.parametrize("load", [0.85, 1.2])
def test_a_load_change_on_a_gear_that_fills_few_bands_raises_nothing(tmp_path, load):
    """No model, no gear found: a load change moves the two mesh bands and the resonance's,
    not the other five, so the factor common to every band hardly moves; the lines' height
    above the spectrum's floor does, and the bands are judged over it."""
    run = gearwatch("replay", str(few_band_gear(tmp_path / "load.npz", load=load)),
                    "--profile", "baseline", "--baseline-seconds", "8", "--json", "-")
    assert run.returncode == 0, run.stderr
    (rec,) = json.loads(run.stdout)["recordings"]
    assert rec["false_alarms"] == 0, rec


def test_a_band_grown_on_a_gear_that_fills_few_bands_is_found(tmp_path):
    """The band of the mesh line grown 15 % as a whole lifts the line and the floor around
    it alike: the lines' height does not move, and the growth is found."""
    run = gearwatch("replay", str(few_band_gear(tmp_path / "lift.npz", lift=3)),
                    "--profile", "baseline", "--baseline-seconds", "8", "--json", "-")
    assert run.returncode == 0, run.stderr
    (rec,) = json.loads(run.stdout)["recordings"]
    assert rec["false_alarms"] == 0 and rec["delay"] <= 10.0, rec


def test_a_gear_train_given_without_a_model_gives_the_speed_its_bins_are_around(tmp_path):
    """The same gearbox with its gears given (``--gears 23:61 --rpm 1800``, no model): the
    replay follows the speed by the lines of the spectrum, binned around 1800 rpm, and takes
    the bands' common factor for the load, so a ramp to 0.7 × speed and back and load steps
    of ±20 % raise nothing, and a tooth's impacts once back at the nominal point are found
    within 3 s."""
    import gearsignal as gs

    p = dataclasses.replace(gs.GearboxParams(), stages=((23, 61),), nominal_rpm=1800.0,
                            fs=12800.0)
    speed = [gs.Change(10.0, 0.7, ramp=4.0), gs.Change(18.0, 1.0, ramp=4.0)]
    load = [gs.Change(26.0, 1.2, ramp=0.2), gs.Change(32.0, 0.8, ramp=0.2),
            gs.Change(38.0, 1.0, ramp=0.2)]
    sig = gs.generate(p, 52.0, speed=speed, load=load, faults=[gs.ToothFault(46.0, 1.0)],
                      seed=3)
    path = gs.write_recording(sig, tmp_path / "changes.npz",
                              {"condition": "defect", "defect": "tip", "onset": 46.0})
    run = gearwatch("replay", str(path), "--profile", "baseline", "--baseline-seconds", "8",
                    "--gears", "23:61", "--rpm", "1800", "--json", "-")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    (rec,) = report["recordings"]
    assert rec["false_alarms"] == 0 and rec["delay"] <= 3.0, rec
    # the slow point is a bin of its own, in rpm, too short to be learned
    bins = {x["bin"]: x["done"] for x in report["learning"]["vs"]}
    assert bins == {"1800 rpm": True, "1260 rpm": False}, report["learning"]
