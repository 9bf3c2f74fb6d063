"""Renders one fixed scene with one of Drake's render engines and saves the images (.npz).

``python -m tests.service.drake_render gltf|vtk OUT.npz [SERVICE_URL]``: run in a subprocess by
test_drake_client.py, so that a render engine that cannot start (no EGL) fails that process,
not the test run. The scene: a box and a sphere in Drake's z-up world, seen by a camera at the
origin (looking along +Z) with off-centre intrinsics, rendered with two depth ranges.
"""

from __future__ import annotations

import sys

import numpy as np

W, H = 160, 120
INTRINSICS = (150.0, 130.0, 83.0, 57.0)  # fx, fy, cx, cy
SHAPES = [("box", (1.0, 0.8, 0.5), (0.2, 0.1, 3.0), 5), ("sphere", (0.4,), (-0.6, -0.3, 2.0), 305)]
DEPTH_RANGES = {"wide": (0.1, 9.0), "cut": (1.8, 2.7)}


def main(engine: str, out: str, url: str = "") -> None:
    from pydrake import geometry
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo

    scene_graph = geometry.SceneGraph()
    if engine == "gltf":
        params = geometry.RenderEngineGltfClientParams(base_url=url)
        scene_graph.AddRenderer(engine, geometry.MakeRenderEngineGltfClient(params))
    else:
        params = geometry.RenderEngineVtkParams(backend="EGL")
        scene_graph.AddRenderer(engine, geometry.MakeRenderEngineVtk(params))
    source = scene_graph.RegisterSource("test")
    for index, (kind, size, position, label) in enumerate(SHAPES):
        shape = geometry.Box(*size) if kind == "box" else geometry.Sphere(*size)
        instance = geometry.GeometryInstance(RigidTransform(list(position)), shape, f"g{index}")
        properties = geometry.PerceptionProperties()
        properties.AddProperty("label", "id", geometry.RenderLabel(label))
        properties.AddProperty("phong", "diffuse", geometry.Rgba(0.8, 0.3, 0.2, 1.0))
        instance.set_perception_properties(properties)
        scene_graph.RegisterAnchoredGeometry(source, instance)
    context = scene_graph.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(context)
    core = geometry.RenderCameraCore(
        engine, CameraInfo(W, H, *INTRINSICS), geometry.ClippingRange(0.01, 10.0), RigidTransform()
    )
    world = scene_graph.world_frame_id()
    images = {}
    for name, depth_range in DEPTH_RANGES.items():
        camera = geometry.DepthRenderCamera(core, geometry.DepthRange(*depth_range))
        depth = query.RenderDepthImage(camera, world, RigidTransform())
        images[f"depth_{name}"] = np.array(depth.data, np.float32).reshape(H, W)
    label = query.RenderLabelImage(geometry.ColorRenderCamera(core), world, RigidTransform())
    color = query.RenderColorImage(geometry.ColorRenderCamera(core), world, RigidTransform())
    images["label"] = np.array(label.data).reshape(H, W)
    images["color"] = np.array(color.data).reshape(H, W, 4)
    np.savez(out, **images)


if __name__ == "__main__":
    main(*sys.argv[1:])
