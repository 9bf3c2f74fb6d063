"""A CPU rasterizer in numpy: scene → visibility buffer → shaded image and depth.

Public entry points:

- :func:`renderer.render.render` — ``render(scene, settings, limits=None, cancel=None,
  progress=None) -> RenderResult``.
- :func:`renderer.loading.load_scene` — a scene from a request body (``{"gltf": ...}``,
  ``{"glb": ...}``, native JSON) or from file bytes plus supplied assets.
- :func:`renderer.outputs.encode_output` — PNG/EXR bytes of one named output.
"""

from renderer import kernels as _kernels  # noqa: F401 - sets numba's threading layer first

__all__ = ["__version__"]
__version__ = "0.1.0"
