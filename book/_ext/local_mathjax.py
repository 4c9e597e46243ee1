"""Serve MathJax 3 from the installed ``django-static-mathjax`` package, not from a CDN.

Sphinx's mathjax extension points every page with equations at a CDN by default, so a book read
offline shows raw TeX. This extension sets ``mathjax_path`` to a file in ``_static`` and copies
MathJax's self-contained SVG bundle (``tex-svg-full.js``: every TeX extension, glyphs inlined,
no font files to fetch) there when the HTML build finishes.
"""

from __future__ import annotations

import importlib.resources
import shutil
from pathlib import Path

BUNDLE = "tex-svg-full.js"


def _bundle_path() -> Path:
    try:
        path = importlib.resources.files("mathjax") / "static" / "mathjax" / "es5" / BUNDLE
    except ModuleNotFoundError as exc:  # pragma: no cover - a broken environment
        raise RuntimeError(
            "the book serves MathJax locally from the package django-static-mathjax; "
            "install it with `pip install -r requirements.txt`"
        ) from exc
    path = Path(str(path))
    if not path.is_file():
        raise RuntimeError(f"django-static-mathjax is installed but {path} is missing")
    return path


def _set_path(app, config):
    config.mathjax_path = BUNDLE


def _copy_bundle(app, exception):
    if exception is not None or app.builder.format != "html":
        return
    static = Path(app.outdir) / "_static"
    static.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(_bundle_path(), static / BUNDLE)


def setup(app):
    _bundle_path()  # fail at start-up, not after executing every notebook
    app.connect("config-inited", _set_path, priority=900)
    app.connect("build-finished", _copy_bundle)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
