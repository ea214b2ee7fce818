"""Sphinx configuration of rompla's documentation site (MyST Markdown pages, autodoc)."""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
# The local extension (the dataclass-fields directive of the reference pages).
sys.path.insert(0, str(DOCS / "_ext"))

import rompla  # noqa: E402

project = "rompla"
author = "the rompla authors"
copyright = "the rompla authors"
release = version = rompla.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "rompla_fields",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
# Not pages: the build, the benches' result files, the tutorial's shipped files (included into
# tutorial.md), the local extension and the scripts beside the pages.
exclude_patterns = ["_build", "results", "tutorial", "_ext", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
# Headings get anchors, so that pages can link to a section (`page.md#a-section`).
myst_heading_anchors = 3

# The docstrings are Google style (Args:, Returns:, Attributes:), but for LWPR's.
napoleon_google_docstring = True
# `Attributes:` as fields of their class rather than separate `.. attribute::` objects: a
# docstring may document two at once ("sample_low, sample_high: ..."), and a dataclass's
# fields are already in its signature.
napoleon_use_ivar = True
# LWPR's docstring is NumPy style (``Parameters`` / ``----------``), as scikit-learn's are.
napoleon_numpy_docstring = True
# Napoleon escapes a trailing underscore (scikit-learn's fitted attributes, ``n_pruned_``) only
# with this set; unescaped, reStructuredText reads ``name_`` as a link to a target ``name``.
strip_signature_backslash = True

autodoc_member_order = "bysource"
# Signatures keep their annotations as written; the descriptions say what the types mean.
autodoc_typehints = "signature"
# Docstrings refer to module-internal names in ``double backquotes``: literal text, not links.
default_role = "literal"

html_theme = "furo"
html_title = f"rompla {release}"
html_static_path: list[str] = []
