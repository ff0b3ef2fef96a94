"""What differs between Linux, macOS and Windows: each branch, with the platform faked where
the branch needs no Win32 call, and the sources free of POSIX-only calls outside them."""

from __future__ import annotations

import ast
import os
import re
import signal
import socket
import sys
from pathlib import Path

import pytest

from monitor import atomic, portable
from monitor.net import port_check_option

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def windows(monkeypatch):
    """The Windows branches of `monitor.portable`, and an `os.open` that refuses folders as
    Windows does."""
    monkeypatch.setattr(portable, "WINDOWS", True)
    real_open = os.open

    def open_no_folder(path, flags, *args, **kwargs):
        if os.path.isdir(path):
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", open_no_folder)


@pytest.mark.parametrize(("platform", "env", "desktop"), [
    ("linux", {}, False),
    ("linux", {"DISPLAY": ":0"}, True),
    ("linux", {"WAYLAND_DISPLAY": "wayland-0"}, True),
    ("darwin", {}, True),
    ("win32", {}, True),
])
def test_a_desktop_is_a_display_on_linux_and_always_there_on_windows_and_macos(
        monkeypatch, platform, env, desktop):
    monkeypatch.setattr(sys, "platform", platform)
    monkeypatch.setattr(portable, "WINDOWS", platform == "win32")
    assert portable.has_desktop(env) is desktop


def test_owner_only_sets_0600_on_posix_and_leaves_windows_to_the_folder(tmp_path, monkeypatch):
    path = tmp_path / "state"
    path.write_text("x")
    for windows, expected in ((True, 0o644), (False, 0o600)):
        os.chmod(path, 0o644)
        monkeypatch.setattr(portable, "WINDOWS", windows)
        fd = os.open(path, os.O_RDONLY)
        try:
            portable.owner_only(fd)
        finally:
            os.close(fd)
        assert os.stat(path).st_mode & 0o777 == expected


def test_an_atomic_write_needs_no_folder_open_on_windows(tmp_path, windows, monkeypatch):
    path = tmp_path / "baseline-vs.json"
    path.write_text("old", encoding="utf-8")
    atomic.write_text(path, '{"units": "g·mm"}')
    assert path.read_text(encoding="utf-8") == '{"units": "g·mm"}'
    assert [p.name for p in tmp_path.iterdir()] == ["baseline-vs.json"]
    monkeypatch.setattr(portable, "WINDOWS", False)  # the POSIX branch opens the folder
    with pytest.raises(PermissionError):
        atomic.write_text(path, "{}")


def test_pread_without_os_pread_reads_the_same_bytes(tmp_path, monkeypatch):
    path = tmp_path / "j"
    path.write_bytes(bytes(range(256)) * 40)
    fd = os.open(path, os.O_RDONLY | portable.BINARY)
    try:
        expected = [os.pread(fd, n, at) for n, at in ((10, 0), (300, 5000), (500, 10000))]
        monkeypatch.delattr(os, "pread")
        got = [portable.pread(fd, n, at) for n, at in ((10, 0), (300, 5000), (500, 10000))]
    finally:
        os.close(fd)
    assert got == expected and len(got[2]) == 240  # short only at the file's end


def test_the_stop_signals_reach_the_handler():
    assert {signal.SIGTERM, signal.SIGINT} <= set(portable.STOP_SIGNALS)
    assert len(portable.STOP_SIGNALS) == 2 + hasattr(signal, "SIGBREAK")  # Ctrl-Break
    got = []
    before = {s: signal.getsignal(s) for s in portable.STOP_SIGNALS}
    try:
        portable.on_stop(lambda signum, frame: got.append(signum))
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    assert got == [signal.SIGTERM, signal.SIGINT]


def test_a_followed_file_can_be_renamed_and_deleted_while_open(tmp_path):
    # on Windows this takes the CreateFileW branch, whose share modes allow it
    path = tmp_path / "run.DTA"
    path.write_bytes(b"first")
    with portable.open_shared(path) as fh:
        assert fh.read() == b"first"
        with open(path, "ab") as writer:
            writer.write(b" second")
        assert fh.read() == b" second"
        path.rename(tmp_path / "run-1.DTA")
        (tmp_path / "run-1.DTA").unlink()
    with pytest.raises(FileNotFoundError):
        portable.open_shared(path)


def test_the_port_check_takes_the_exclusive_option_on_windows(monkeypatch):
    assert port_check_option() == socket.SO_REUSEADDR
    monkeypatch.setattr(portable, "WINDOWS", True)
    monkeypatch.setattr(socket, "SO_EXCLUSIVEADDRUSE", -5, raising=False)  # winsock2.h: ~4
    assert port_check_option() == -5


# -- no POSIX-only call outside a branch for Windows -----------------------------------------

POSIX_ONLY = re.compile(
    r"\bimport (fcntl|pwd|grp|termios|resource|posix)\b|\bfrom (fcntl|pwd|grp|termios|resource)\b"
    r"|\bos\.(fchmod|fchown|chown|lchown|pread|pwrite|geteuid|getuid|getegid|getgid|setsid"
    r"|killpg|getpgid|fork|nice|sched_\w+|mkfifo|getloadavg|sync|statvfs|O_NOFOLLOW|O_DIRECTORY"
    r"|O_CLOEXEC)\b|\bsignal\.(SIGKILL|SIGHUP|SIGUSR1|SIGUSR2|SIGALRM|SIGCHLD|SIGQUIT|alarm"
    r"|setitimer|pthread_\w+)\b|pass_fds|preexec_fn|/proc/|/usr/lib/|/dev/|DISPLAY|symlink_to"
    r"|SO_REUSEADDR|AF_UNIX|ctypes\.CDLL\(None\)")
"""Calls, modules and paths that CPython on Windows lacks, or that mean something else there."""

ALLOWED = {
    # where, what: the branch that guards it
    ("monitor/portable.py", "DISPLAY"): "has_desktop: only off Windows and macOS",
    ("monitor/portable.py", "os.fchmod"): "owner_only: where it exists, and not on Windows",
    ("monitor/portable.py", "os.pread"): "pread: where it exists, else seek and read",
    ("monitor/outputs/rerun.py", "DISPLAY"): "docs and the message of has_desktop's False",
    ("monitor/net.py", "SO_REUSEADDR"): "port_check_option: off Windows",
    ("monitor/outputs/viewer.py", "preexec_fn"): "only with sys.platform == 'linux'",
    ("monitor/outputs/viewer.py", "ctypes.CDLL(None)"): "_die_with_parent: Linux's preexec_fn",
    ("monitor/cli/view.py", "DISPLAY"): "the message of has_desktop's False",
    ("monitor/runtime/daemon.py", "os.sched_getaffinity"): "cores: where it exists",
    ("monitor/bench/scale.py", "os.sched_getaffinity"): "_pinning 'threads': Linux only",
    ("monitor/bench/scale.py", "os.sched_setaffinity"): "_pinning 'threads': Linux only",
    ("monitor/bench/scale.py", "/proc/"): "_pinning 'threads': Linux only",
    ("monitor/bench/scale.py", "symlink_to"): "falls back to a hard link",
    ("monitor/bench/drivers.py", "/proc/"): "_PEAK_RSS: where /proc is, else psutil's peak",
    ("monitor/trends/server.py", "/usr/lib/"): "binaries: the Debian folder off Windows",
    ("monitor/trends/server.py", "os.geteuid"): "where it exists (no root on Windows)",
    ("monitor/trends/server.py", "import pwd"): "only under a POSIX root",
    ("monitor/trends/server.py", "os.chown"): "only under a POSIX root",
    ("monitor/outputs/recorder_main.py", "os.nice"): "_lower_priority: where it exists",
    ("monitor/runtime/sdnotify.py", "AF_UNIX"): "only under systemd, with NOTIFY_SOCKET set",
}


def posix_only_sites() -> dict[tuple[str, str], list[int]]:
    """(file, call) -> the lines of the product's sources where it appears."""
    sites: dict[tuple[str, str], list[int]] = {}
    for root in ("monitor", "drivers", "offline_model"):
        for path in sorted((ROOT / root).rglob("*.py")):
            name = path.relative_to(ROOT).as_posix()
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                for m in POSIX_ONLY.finditer(line):
                    sites.setdefault((name, m.group(0)), []).append(n)
    return sites


def test_every_posix_only_call_is_in_a_branch_for_windows():
    sites = posix_only_sites()
    unguarded = {f"{f}:{lines[0]}: {what}" for (f, what), lines in sites.items()
                 if (f, what) not in ALLOWED}
    assert not unguarded, "POSIX-only calls without a Windows branch: " + ", ".join(
        sorted(unguarded))
    assert set(ALLOWED) == set(sites), f"no longer there: {set(ALLOWED) - set(sites)}"


def test_the_grep_finds_what_it_looks_for():
    found = POSIX_ONLY.findall("import fcntl\nos.fchmod(fd)\nPopen(x, pass_fds=(3,))")
    assert len(found) == 3


def _os_open_calls(tree: ast.AST):
    for n in ast.walk(tree):
        if (isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                and n.func.attr == "open" and isinstance(n.func.value, ast.Name)
                and n.func.value.id == "os"):
            yield n


def test_every_os_open_of_a_file_is_binary():
    """Windows opens in text mode otherwise: each ``\\n`` written becomes ``\\r\\n``."""
    text_mode = []
    for root in ("monitor", "drivers", "offline_model"):
        for path in (ROOT / root).rglob("*.py"):
            for call in _os_open_calls(ast.parse(path.read_text(encoding="utf-8"))):
                flags = ast.unparse(call.args[1])
                if "BINARY" not in flags and not (path.name == "portable.py"
                                                  and flags == "os.O_RDONLY"):
                    text_mode.append(f"{path.relative_to(ROOT)}:{call.lineno}")
    assert not text_mode  # the exception: sync_folder's folder, never on Windows


# Text read or written without naming its encoding takes the locale's (cp1252 on a Windows
# PC): "g·mm" and "°" would be written in it and refused by tomllib. Two stay, both ASCII:
ASCII_ONLY = {
    ("monitor/detection/profile.py", "write_text"): "json.dumps, ensure_ascii",
    ("monitor/detection/profile.py", "read_text"): "the shipped profile, ASCII only",
}


def test_every_text_file_names_its_encoding():
    missing = set()
    for root in ("monitor", "drivers", "offline_model"):
        for path in (ROOT / root).rglob("*.py"):
            name = path.relative_to(ROOT).as_posix()
            for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(n, ast.Call):
                    continue
                f = n.func
                call = f.id if isinstance(f, ast.Name) else getattr(f, "attr", "")
                keywords = {k.arg for k in n.keywords}
                if "encoding" in keywords or (isinstance(f, ast.Attribute)
                                              and ast.unparse(f.value) == "atomic"):
                    continue
                if call in ("read_text", "write_text"):
                    missing.add((name, call))
                elif call == "open" and isinstance(f, ast.Name):
                    mode = n.args[1] if len(n.args) > 1 else next(
                        (k.value for k in n.keywords if k.arg == "mode"), None)
                    if not (isinstance(mode, ast.Constant) and "b" in mode.value):
                        missing.add((name, f"open:{n.lineno}"))
                elif call in ("run", "Popen", "check_output") and "text" in keywords:
                    missing.add((name, f"{call}:{n.lineno}"))
    assert missing <= set(ASCII_ONLY), missing - set(ASCII_ONLY)
    assert (ROOT / "monitor/data/paper_rig_profile.json").read_bytes().isascii()


def test_children_run_on_python_even_under_the_windows_service_host(monkeypatch, tmp_path):
    assert portable.python() == sys.executable
    monkeypatch.setattr(sys, "executable", str(tmp_path / "Lib/site-packages/win32/"
                                                          "pythonservice.exe"))
    monkeypatch.setattr(sys, "exec_prefix", str(tmp_path))
    assert portable.python() == str(tmp_path / "python.exe")
