"""The public entry point: ``from renderer.render import render, RenderResult``.

The pipeline itself lives in :mod:`renderer.pipeline` (orchestration in
:mod:`renderer.pipeline.render`).
"""

from renderer.pipeline.render import RenderResult, render

__all__ = ["RenderResult", "render"]
