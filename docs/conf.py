"""Sphinx configuration of the sb3-adherence documentation (``make docs`` builds it with warnings as errors)."""

import sb3_adherence

project = "sb3-adherence"
author = "sb3-adherence developers"
release = sb3_adherence.__version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.autosummary", "sphinx.ext.mathjax"]

# Pages are Markdown (MyST); section anchors such as page.md#config-keys resolve down to level-3 headings.
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

# The API reference: one page per module, found by walking the package, so a module added or renamed documents
# itself. The docstrings are Sphinx ``:param:`` fields (no napoleon). Each object is documented where it is
# defined: a package's ``__all__`` re-exports are not documented again under the package.
autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
templates_path = ["_templates"]

exclude_patterns = ["_build"]
html_theme = "furo"
html_title = "sb3-adherence"

# Docstrings that the build cannot read as written, until their modules are fixed:
# - RewardWeights (envs/lane_change/logic.py) writes the absolute value |v - v_des|, which reStructuredText reads
#   as a substitution; it is defined here as that same text.
rst_prolog = r".. |v - v_des| replace:: \|v - v_des\|"
# - offline.py's :mod:`.adherence_dqn` matches both the package and its module (Sphinx warns "more than one target").
suppress_warnings = ["ref.python"]
