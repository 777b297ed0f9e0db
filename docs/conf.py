"""Sphinx configuration of the UC-Ika sim docs (MyST Markdown pages, autodoc of the core modules).

Built by scripts/test.sh with warnings as errors: sphinx-build -W -b html docs docs/_build/html
"""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
# The packages' sources, so that autodoc reads the code as it is in the tree (no build needed).
for package in ("ucika_sim", "ucika_optimiser"):
    sys.path.insert(0, str(ROOT / "src" / package))

project = "UC-Ika sim"
author = "UC-Ika sim"
extensions = ["myst_parser", "sphinx.ext.autodoc"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_generated"]
myst_heading_anchors = 3
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "undoc-members": False}
html_theme = "alabaster"


def _as_written(app, what, name, obj, options, lines):
    # The docstrings are written for help() and the source (hanging-indent field lists, equations in
    # plain text), not for reStructuredText: the reference shows each exactly as written.
    if lines:
        lines[:] = ["::", ""] + ["    " + line for line in lines] + [""]


def _write_parameter_tables(app):
    sys.path.insert(0, str(ROOT / "docs"))
    from parameter_tables import write_tables

    write_tables(ROOT / "docs" / "_generated")


def setup(app):
    app.connect("builder-inited", _write_parameter_tables)
    app.connect("autodoc-process-docstring", _as_written)
