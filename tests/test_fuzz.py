"""Hostile input of every format and config ends in a clean result or one clear error.

The corpus (`fuzz_corpus`, about 1150 cases) mutates valid files of every reader, sidecar,
manifest, configuration, command table, profile, baseline and SCPI reply. Each case must end
either accepted (an input the mutation left valid) or in a `GearwatchError` whose one-line
message names the case's file (the instrument, for SCPI replies); never another exception,
a hang or a memory blow-up. Cases marked ``error`` must be refused, ``ok`` accepted.

How it runs, and why: the cases go through one worker subprocess (`fuzz_worker`) that
processes them one after another, so the imports are paid once and the whole corpus takes
seconds. The worker's address space is capped with ``setrlimit`` (1 GiB above its start), so
an input that makes a reader allocate gigabytes fails fast with a `MemoryError` instead of
taking the CI machine down, as it would in-process; the kernel's resident high-water mark,
reset before every case, gives each case's true peak memory (tracemalloc would miss memory
numpy or a C library takes outside Python's allocator). The parent waits at most
`TIME_CAP` seconds per answer and kills a worker that hangs, even inside C code where an
in-process alarm could not interrupt it, then goes on in a new worker. A seeded generator
rather than hypothesis: the same cases run on every CI run, each reproducible by its id, and
counted per format; hypothesis's search runs in-process, where neither cap can be enforced.
"""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict

import fuzz_corpus
import fuzz_worker
import numpy as np
import pytest
from conftest import SHARED_DATA

#: Longest a case may take, s (a hang); the slowest valid ones take about 0.3 s.
TIME_CAP = 10.0

#: Most memory a case may add to the worker's resident set, MB.
MEMORY_CAP_MB = 200.0


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    """(cases by format, worker answers by case id) for the whole corpus."""
    dta = SHARED_DATA / "mistras-dta" / "210527-CH1-15.DTA"
    cases = fuzz_corpus.build(tmp_path_factory.mktemp("fuzz"), dta if dta.is_file() else None)
    by_format = defaultdict(list)
    for case in cases:
        by_format[case.format].append(case)
    return by_format, fuzz_worker.run(cases, time_cap=TIME_CAP)


def failure(case: fuzz_corpus.Case, answer: dict) -> str | None:
    """Why ``answer`` is wrong for ``case``, or None when it is right."""
    status, message = answer["status"], answer["message"]
    if status in ("crash", "hang", "died"):
        return f"{status} {answer['type']}: {message}"
    if answer["rss_mb"] is not None and answer["rss_mb"] > MEMORY_CAP_MB:
        return f"took {answer['rss_mb']:.0f} MB"
    if status == "ok":
        return "accepted, should be refused" if case.expect == fuzz_corpus.ERROR else None
    if case.expect == fuzz_corpus.OK:
        return f"refused a valid input: {message}"
    names = "127.0.0.1" if case.format == "scpi" else case.id
    if names not in message:
        return f"the message does not name the file: {message}"
    if "\n" in message:
        return f"the message is not one line: {message!r}"
    return None


@pytest.mark.parametrize("fmt", fuzz_corpus.FORMATS)
def test_every_case_ends_accepted_or_in_one_clear_error(outcomes, fmt):
    by_format, answers = outcomes
    if fmt == "dta" and not by_format[fmt]:
        pytest.skip(f"the real AEwin recording is not at {SHARED_DATA}")
    cases = by_format[fmt]
    assert len(cases) >= 30, f"the {fmt} corpus shrank to {len(cases)} cases"
    wrong = [f"{c.id} ({c.what}): {why}" for c in cases
             if (why := failure(c, answers[c.id])) is not None]
    assert not wrong, f"{len(wrong)} of {len(cases)} {fmt} cases:\n" + "\n".join(wrong)


def test_the_corpus_holds_both_outcomes(outcomes):
    """Mutations that leave a file valid are accepted, so the readers are not refusing all."""
    _, answers = outcomes
    statuses = [a["status"] for a in answers.values()]
    assert statuses.count("ok") >= 100 and statuses.count("error") >= 500


# -- through the command line ----------------------------------------------------------------

def gearwatch(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "monitor", *args], capture_output=True,
                          text=True, timeout=120)


def assert_one_line_error(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gearwatch: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_replay_of_an_npy_claiming_gigabytes_is_exit_2(tmp_path):
    path = tmp_path / "huge.npy"
    np.save(path, np.zeros((2, 100)))
    path.write_bytes(path.read_bytes().replace(b"(2, 100)", b"(2, 100000000)", 1))
    assert_one_line_error(gearwatch("replay", str(path)), str(path), "claims")


def test_replay_of_a_header_only_csv_is_exit_2(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("# fs = 10000\nt,vs\n")
    assert_one_line_error(gearwatch("replay", str(path)), str(path), "no samples")


def test_replay_of_a_manifest_that_is_not_utf8_is_exit_2(tmp_path):
    path = tmp_path / "manifest.toml"
    path.write_bytes(b'[[recordings]]\nfile = "\xff\xfe.npz"\n')
    assert_one_line_error(gearwatch("replay", str(path)), str(path), "byte offset 23")


def test_run_with_a_replay_loop_of_the_wrong_type_is_exit_2(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "r"\n[sources.rec]\ndriver = "replay"\n'
                      '[sources.rec.options]\npath = "x.npz"\nloop = "yes"\n'
                      '[channels.vs]\nsource = "rec"\n')
    assert_one_line_error(gearwatch("run", "--config", str(config)), str(config),
                          "sources.rec", "option loop")
