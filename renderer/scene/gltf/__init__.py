"""glTF 2.0 importer: ``.glb`` / ``.gltf`` (+ supplied assets) →
:class:`renderer.scene.model.Scene`.

See docs/gltf.md for what is supported and the error paths.
"""

from renderer.scene.gltf.loader import SUPPORTED_EXTENSIONS, load_gltf

__all__ = ["SUPPORTED_EXTENSIONS", "load_gltf"]
