"""What a command prints on stderr beside its result on a machine's first run."""

from __future__ import annotations

import re

#: The line a cold kernel cache prints before compiling (`monitor.kernels.announce_compile`).
COMPILE = re.compile(r"^compiling the [\w ]+ kernels \(first run only, about a minute\)…\n",
                     re.MULTILINE)


def errors(stderr: str) -> str:
    """A command's ``stderr`` without the compile notice, which only a cold cache prints."""
    return COMPILE.sub("", stderr)
