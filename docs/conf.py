"""Sphinx configuration for sklift."""

import importlib
import os
import re
import sys
from pathlib import Path

from sphinx.pycode import ModuleAnalyzer

import sklift

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
os.environ.setdefault("MPLBACKEND", "Agg")

project = "sklift"
author = "the sklift developers"
copyright = "2026, the sklift developers"
release = version = sklift.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    # Ships MathJax (3.2.2) and copies it to ``_static/mathjax/`` at the end of the build, so that
    # math renders in a browser without a network: the default ``mathjax_path`` is a CDN address.
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "**.codeobj.json"]
html_theme = "pydata_sphinx_theme"
html_title = "sklift"
html_theme_options = {"navigation_with_keys": False, "show_toc_level": 2}
# Relative to ``_static/``: the files sphinx-mathjax-offline copies there, never a CDN.
mathjax_path = "mathjax/tex-chtml.js"
html_static_path = ["_static"]
html_css_files = ["sklift.css"]  # long lines in code blocks wrap instead of running off the page

autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()
nitpicky = False

intersphinx_mapping = {}  # no network on the build machines

sphinx_gallery_conf = {
    "examples_dirs": str(HERE.parent / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "backreferences_dir": "generated/backreferences",
    "doc_module": ("sklift",),
    "reference_url": {"sklift": None},
    "within_subsection_order": "FileNameSortKey",
    "remove_config_comments": True,
    "show_memory": False,
    "matplotlib_animations": False,
    # Examples print what they show; a cell ending in ``ax.set_title(...)`` prints nothing.
    "capture_repr": (),
    # The examples run in parallel, one per core (joblib gives each worker its share of the
    # threads, so torch's small models do not oversubscribe the cores).
    "parallel": max(1, min(4, os.cpu_count() or 1)),
}

# The API reference lists every public name of every public subpackage (their ``__all__``), so a
# name that lands in the code appears in the docs without editing this folder.
SUBPACKAGES = [
    ("sklift.datasets", "Data sets and the rig simulator"),
    ("sklift.io", "File formats"),
    ("sklift.cameras", "Cameras and calibration"),
    ("sklift.triangulation", "Triangulation"),
    ("sklift.preprocessing", "Preprocessing"),
    ("sklift.lifting", "Lifting: from one camera view to 3D"),
    ("sklift.nn", "Lifting models"),
    ("sklift.metrics", "Metrics"),
    ("sklift.model_selection", "Model selection"),
    ("sklift.plotting", "Plotting"),
    ("sklift.utils", "Utilities"),
]


def _write_api_reference():
    lines = ["API reference", "=============", "", "Every public name of sklift.", ""]
    for modname, title in SUBPACKAGES:
        try:
            module = importlib.import_module(modname)
        except ImportError:
            continue
        names = sorted(getattr(module, "__all__", []))
        if not names:
            continue
        lines += [f"``{modname}``: {title}", "-" * (len(modname) + len(title) + 6), ""]
        lines += [f".. automodule:: {modname}", "   :no-members:", "   :no-inherited-members:", ""]
        lines += [
            f".. currentmodule:: {modname}",
            "",
            ".. autosummary::",
            "   :toctree: generated/",
        ]
        lines += ["   :template: autosummary.rst", "", *[f"   {n}" for n in names], ""]
    text = "\n".join(lines)
    path = HERE / "api.rst"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


_write_api_reference()


# A type line such as ``ndarray of shape (n_features_in_,)`` names an attribute; docutils would
# read ``n_features_in_`` as a reference to a target.  Make such names literal before numpydoc
# (priority 500) renders the docstring.
_ATTRIBUTE = re.compile(r"(?<![\w`])([A-Za-z]\w*_)(?=[,)\s]|$)")
_SHAPE = re.compile(r"shape \(([^)]*)\)")


def _literal_attributes_in_shapes(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        if "shape (" in line:
            lines[i] = _SHAPE.sub(
                lambda m: "shape (" + _ATTRIBUTE.sub(r"``\1``", m.group(1)) + ")", line
            )


# A constant exported by a package ``__init__`` (``SCENARIOS``, ``PAPER_TABLE``) is documented by
# the docstring under its assignment in the private module that defines it.  autodoc looks for
# that docstring in the package only, and falls back to the docstring of the object's type (a
# dict's, a DataFrame's): take the private module's instead.
def _constant_docstring(app, what, name, obj, options, lines):
    if what != "data":
        return
    package, _, attr = name.rpartition(".")
    for modname, module in sorted(sys.modules.items()):
        if not modname.startswith(package + "._") or module is None:
            continue
        try:
            docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
        except Exception:  # modules without source
            continue
        if ("", attr) in docs:
            lines[:] = list(docs[("", attr)])
            return
    lines[:] = []


def setup(app):
    app.connect("autodoc-process-docstring", _constant_docstring, priority=300)
    app.connect("autodoc-process-docstring", _literal_attributes_in_shapes, priority=400)
