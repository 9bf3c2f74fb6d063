"""Shading: from a visibility buffer to colour.

- :mod:`renderer.shading.shader`: the per-pixel shading of every mode;
- :mod:`renderer.shading.lighting`: the Phong/Blinn light sums;
- :mod:`renderer.shading.shadows`: shadow maps;
- :mod:`renderer.shading.environment`: environment maps (reflections, background);
- :mod:`renderer.shading.texturing`: texture maps applied in shading;
- :mod:`renderer.shading.surface`: normal and bump mapping, uv projections.
"""
