"""Sphinx configuration of the smajoint docs site.

    pip install -e '.[docs]'
    python -m sphinx -W --keep-going -b html docs docs/_build/html

Pages are Markdown (MyST); the API reference is autodoc of the docstrings, whose roles
(:class:, :func:, :data:, :mod:) are Sphinx's own. The catalogue pages (parameters,
experiments, controllers, columns) and the API pages are written from the registries at every
build by ``_ext/catalogue.py``; the results pages (``results/``) by the commands that measure
them.
"""
from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(DOCS.parent))  # the checkout's packages, installed or not

project = "smajoint"
author = "the smajoint authors"
copyright = "the smajoint authors, MIT licence"
release = version = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
    "catalogue",
]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_generated/include"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3  # [text](page.md#a-heading) links
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True}
autodoc_inherit_docstrings = False  # a method without a docstring of its own says nothing (not gymnasium's words)
autodoc_typehints = "none"  # the signatures stay readable; units are in the names
html_theme = "alabaster"
html_static_path: list[str] = []
html_theme_options = {"description": "digital twin, controller and hardware bridge for SMA-wire joints",
                      "fixed_sidebar": True}
