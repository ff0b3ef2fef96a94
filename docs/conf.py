"""Sphinx configuration of the gearwatch documentation.

Built with ``python3 -m sphinx -W --keep-going -b html docs docs/_build/html`` after
``pip install -e ".[docs]"``. The configuration reference is generated from the schemas the
package checks its files with (``_ext/configref.py``), and the API reference from the
docstrings (autosummary over every module).
"""

import re
import shutil
import sys
import types
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE / "_ext")]

from monitor import __version__  # noqa: E402  (the checkout's package, not an installed one)

project = "gearwatch"
author = "the gearwatch authors"
copyright = "gearwatch authors, MIT licence"
version = release = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "numpydoc",
    "configref",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
# the figure scripts beside the pages are Python, not pages; _build is the output
exclude_patterns = ["_build", "classics.py", "detection.py", "trend_stores.py", "_ext",
                    "_templates", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 4  # links such as validation.md#detection-on-a-rig-that-changes

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpy docstrings give types, with units
# pywin32 exists only on Windows: its glue module is documented from Linux all the same
autodoc_mock_imports = ["win32serviceutil", "win32service", "win32event", "servicemanager",
                        "win32api", "win32con", "win32file", "pywintypes"]
# `python -m monitor` runs the command line: it is no module to import and document
autosummary_mock_imports = ["monitor.__main__", *autodoc_mock_imports]

numpydoc_show_class_members = False  # autodoc lists the members; numpydoc only the sections
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "pydata_sphinx_theme"
html_title = f"gearwatch {release}"
html_static_path = ["_static"]
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "header_links_before_dropdown": 5,
}

# -- docstrings -----------------------------------------------------------------------------
# The docstrings write an absolute value or a norm as |x|, which reStructuredText reads as a
# substitution; escaped here so that they read as written, outside inline literals.
_LITERAL = re.compile(r"(``.*?``)")
_BARS = re.compile(r"(?<![\\|\w])\|(?=\S)([^|`\n]*?\S)\|(?![\w|])")


def _escape_bars(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        if line.lstrip().startswith(("|", "+")):  # a line block or a table
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(p if p.startswith("``") else _BARS.sub(r"\\|\1\\|", p)
                           for p in parts)


def _skip_aliases(app, what, name, obj, skip, options):
    """A type alias (``Key = tuple[int | None, int | None]``) has no signature to show."""
    if isinstance(obj, types.GenericAlias | types.UnionType):
        return True
    return None


def _fresh_stubs(app):
    """The API pages are made anew each build: a module moved or removed leaves no page."""
    shutil.rmtree(HERE / "_autosummary", ignore_errors=True)


def setup(app):
    app.connect("builder-inited", _fresh_stubs, priority=400)  # before autosummary writes
    app.connect("autodoc-process-docstring", _escape_bars, priority=600)  # after numpydoc
    app.connect("autodoc-skip-member", _skip_aliases)
