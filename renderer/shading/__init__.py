"""Shading: from a visibility buffer to colour.

- :mod:`renderer.shading.shader`: the per-frame collaborators and the chunk loop;
- :mod:`renderer.shading.modes`: one class per shading mode, ``SHADING_MODES`` by name;
- :mod:`renderer.shading.phong`: the glTF metallic-roughness → Phong mapping;
- :mod:`renderer.shading.materials`: per-material tables, terms at pixels;
- :mod:`renderer.shading.lighting`: the Phong/Blinn light sums;
- :mod:`renderer.shading.shadows`: shadow maps;
- :mod:`renderer.shading.environment`: environment maps (reflections, background), built-ins;
- :mod:`renderer.shading.ibl`: image-based lighting of PBR materials (kernels: ``ibl_kernels``);
- :mod:`renderer.shading.texturing`: texture maps applied in shading;
- :mod:`renderer.shading.surface`: normal and bump mapping, uv projections.
"""
