"""Sphinx configuration of the vunet-gym docs (``pip install -e ".[docs]"``, then
``sphinx-build -W -b html docs out/docs``)."""

from __future__ import annotations

import os
import sys
from importlib.metadata import version as _version

os.environ.setdefault("OMP_NUM_THREADS", "1")  # autodoc imports torch; keep it to one thread
sys.path.insert(0, os.path.abspath(".."))

project = "vunet-gym"
author = "vunet-gym contributors"
copyright = "the vunet-gym contributors"
release = _version("vunet-gym")
version = release

extensions = [
    "myst_parser",  # Markdown pages
    "sphinx.ext.autodoc",  # the API reference, from the docstrings
    "sphinx.ext.napoleon",  # the docstrings' "Args:" / "Returns:" sections (Google style)
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
# the development log is a file of the repository, not a page of the site (its passages
# point at the README as it stood, and it grows every day)
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "experiments.md"]

myst_heading_anchors = 3  # "#a-heading" links between the Markdown pages
myst_enable_extensions = ["colon_fence", "deflist"]

autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "signature"
autodoc_inherit_docstrings = False  # Gymnasium's and SB3's own docstrings stay on their sites
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

html_theme = "furo"
html_title = f"vunet-gym {release}"
html_static_path: list[str] = []


# ---------------------------------------------------------------------------------------------
# The package's docstrings are written to be read as plain text (``help()``, an editor) first.
# Three habits of that style are not reStructuredText; this hook rewrites them for the site
# only, so they build without warnings and read the same:
# - a "- " list straight under a line of text (reST wants a blank line before a list);
# - |x| as an absolute value (reST reads |x| as a substitution);
# - an "Args:" entry that names several arguments in prose ("env, mode, and the keyword
#   arguments of X"), which napoleon cannot split into a name and a description.
import re  # noqa: E402

_BARS = re.compile(r"(?<![\\|`])\|([^|`\s][^|`]*?)\|(?![|`])")
_SHARED_ARGS = re.compile(r"^(\s*)([a-z_]+(?:, [a-z_]+)*),? and the keyword arguments of (.+)$")


def _outside_literals(line: str, fix) -> str:
    """``fix`` applied to the parts of ``line`` outside ``literal`` spans."""
    parts = line.split("``")
    return "``".join(fix(p) if i % 2 == 0 else p for i, p in enumerate(parts))


def _plain_text_docstring(app, what, name, obj, options, lines: list[str]) -> None:
    out: list[str] = []
    in_list: int | None = None  # indentation of the "- " items of the list we are in
    for line in lines:
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if stripped.startswith("- "):
            if in_list != indent and out and out[-1].strip():
                out.append("")
            in_list = indent
        elif not stripped or (in_list is not None and indent <= in_list):
            in_list = None  # a blank line or a line out of the items' continuation ends it
        line = _outside_literals(line, lambda p: _BARS.sub(r"\\|\1\\|", p))
        m = _SHARED_ARGS.match(line)
        if m:
            line = (f"{m.group(1)}{m.group(2)}: as for {m.group(3).rstrip('.')}, with its "
                        "keyword arguments")
        out.append(line)
    lines[:] = out


def setup(app):
    app.connect("autodoc-process-docstring", _plain_text_docstring, priority=100)  # before napoleon
