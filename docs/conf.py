"""Sphinx configuration of the documentation site (``sphinx-build -W docs docs/_build``)."""

from __future__ import annotations

import importlib.metadata

project = "gym_ptp and sb3_ptp"
author = "the gym_ptp developers"
release = importlib.metadata.version("gym_ptp")

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "images"]
html_theme = "furo"
myst_heading_anchors = 4
autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_typehints = "description"
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # third-party docstrings (Gymnasium) are not reST
