"""The pipeline stages, in the order a frame runs them.

camera (view and projection) → geometry (world-space triangles) → clip → rasterize (visibility
buffer) → interpolate (per-pixel attributes) → shade (:mod:`renderer.shading`) → composite →
resolve (supersamples). :mod:`renderer.pipeline.render` is the orchestration; per band of rows
:mod:`renderer.pipeline.bands` runs rasterize → shade → composite
(:mod:`renderer.pipeline.composite`: the frame buffers, blending, the environment behind);
:mod:`renderer.pipeline.resolve` turns the buffers into the outputs; the wireframe mode's edge
pass is :mod:`renderer.pipeline.wireframe`. Each ``*_kernels`` module holds the numba kernels
of the stage beside it (:mod:`renderer.kernels` picks them or the numpy reference).
"""
