"""Sphinx configuration: the user guide and tutorials in Markdown (MyST), the API reference from the
numpydoc-style docstrings (napoleon), and a gallery of the paper's figures drawn from a real run at build
time. Build: ``python -m sphinx -W -b html docs docs/_build/html`` (the ``docs`` extra)."""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

project = "spherebot-cosim"
author = "the spherebot-cosim developers"
copyright = "2026, " + author
from cosim import __version__ as release  # noqa: E402

version = release
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_gallery"]
myst_heading_anchors = 3
napoleon_google_docstring = False
napoleon_numpy_docstring = True
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the docstrings name the types and units
html_theme = "alabaster"
html_static_path = []


def _gallery(app):
    """The paper's figures from a real `reproduce` run into docs/_gallery (once per checkout: kept between
    builds; SPHEREBOT_DOCS_GALLERY=skip leaves the gallery page's pictures out, for quick local builds)."""
    gallery = Path(app.srcdir) / "_gallery"
    if os.environ.get("SPHEREBOT_DOCS_GALLERY") == "skip" or (gallery / "report.md").is_file():
        return
    import io

    from cosim.apps.reproduce import reproduce
    from fmu import build_fmu

    reproduce(gallery, build_fmu(), mode="cs", stream=io.StringIO(), noise_seeds=8)


def setup(app):
    app.connect("builder-inited", _gallery)
