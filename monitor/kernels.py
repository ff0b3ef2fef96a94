"""Where numba keeps the compiled kernels, and whether it has them yet.

numba writes a kernel compiled with ``cache=True`` beside its source (``__pycache__``) unless
``NUMBA_CACHE_DIR`` names a folder. In an installed package that is site-packages, where the
files outlive an uninstall and hide an editable install made afterwards. `use_user_cache`
points numba at the user's cache folder (``~/.cache/gearwatch/numba`` on Linux,
``%LOCALAPPDATA%\\gearwatch\\Cache\\numba`` on Windows) unless the user named one; it runs
before numba is imported (``monitor/__init__.py``), because numba reads its settings once.

Compiling every kernel takes about a minute on a first run. `announce_compile` says so on
stderr when the cache is cold, and marks it warm once the kernels are in: a marker file in the
cache folder holding a fingerprint of what numba keys its cache on (its version, Python's, the
source files' sizes and modification times), so an upgrade or an edited source counts as cold
again.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import platformdirs

ENV = "NUMBA_CACHE_DIR"
#: The packages whose sources hold numba kernels.
PACKAGES = ("monitor", "drivers", "offline_model")


def use_user_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` to the user's cache folder, unless it is set already."""
    if not os.environ.get(ENV):
        os.environ[ENV] = str(Path(platformdirs.user_cache_dir("gearwatch", appauthor=False))
                              / "numba")


def cache_dir() -> Path | None:
    """The folder numba caches kernels in, or None when it caches beside the sources."""
    folder = os.environ.get(ENV)
    return Path(folder) if folder else None


def fingerprint() -> str:
    """What the cache's validity rests on, one line per item (sorted, so stable)."""
    import numba

    root = Path(__file__).resolve().parent.parent
    lines = [f"numba {numba.__version__}", f"python {sys.version.split()[0]}",
             f"machine {platform.machine()}"]
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            st = path.stat()
            lines.append(f"{path.relative_to(root).as_posix()} {st.st_size} {st.st_mtime_ns}")
    return "\n".join(lines) + "\n"


def _marker(what: str) -> Path | None:
    folder = cache_dir()
    return None if folder is None else folder / f"gearwatch-{what.replace(' ', '-')}.warm"


def is_warm(what: str) -> bool:
    """Whether ``what``'s kernels were compiled into the cache for these sources."""
    marker = _marker(what)
    try:
        return marker is not None and marker.read_text(encoding="utf-8") == fingerprint()
    except OSError:
        return False


@contextmanager
def announce_compile(what: str) -> Iterator[bool]:
    """Around the code that compiles ``what``'s kernels: one progress line on stderr when the
    cache is cold, the cache marked warm when the code returns. Yields whether it was cold."""
    cold = not is_warm(what)
    if cold:
        print(f"compiling the {what} kernels (first run only, about a minute)…",
              file=sys.stderr, flush=True)
    yield cold
    marker = _marker(what)
    if cold and marker is not None:
        try:
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.write_text(fingerprint(), encoding="utf-8")
        except OSError:  # a read-only cache: numba compiles on every run, and each says so
            pass
