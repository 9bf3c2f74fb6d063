"""The pipeline stages, in the order a frame runs them.

camera (view and projection) → geometry (world-space triangles) → clip → rasterize (visibility
buffer) → interpolate (per-pixel attributes) → shade (:mod:`renderer.shading`) → composite →
resolve (supersamples). :mod:`renderer.pipeline.render` is the orchestration; the wireframe
mode's edge pass is :mod:`renderer.pipeline.wireframe`.
"""
