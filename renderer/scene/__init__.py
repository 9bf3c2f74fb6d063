"""The scene: what is drawn, before any pipeline stage runs.

- :mod:`renderer.scene.model`: the dataclasses (Scene, Node, Mesh, Primitive, Material, Camera,
  Light, textures) every loader builds and the pipeline only reads;
- :mod:`renderer.scene.native`: the native JSON scene format;
- :mod:`renderer.scene.gltf`: the glTF 2.0 importer;
- :mod:`renderer.scene.primitives`: generated meshes (sphere, cube, plane, ...).
"""
