"""Drake's real client: pydrake's ``RenderEngineGltfClient`` rendering through the service,
compared with Drake's own VTK renderer (``RenderEngineVtk``) for the same scene and camera.

Off-centre intrinsics (fx ≠ fy, principal point not at the centre), a box and a sphere in
Drake's z-up world. Depth must agree to float precision wherever VTK sees a surface and be
+inf exactly where VTK sees nothing; labels must agree on every object pixel (the background
is Drake's "don't care", which the protocol asks for). Skipped where pydrake is missing.
"""

from __future__ import annotations

import numpy as np
import pytest

W, H = 160, 120


def _scene_graph(url: str, vtk: bool):
    geometry = pytest.importorskip("pydrake.geometry")
    from pydrake.math import RigidTransform

    scene_graph = geometry.SceneGraph()
    params = geometry.RenderEngineGltfClientParams(base_url=url)
    scene_graph.AddRenderer("gltf", geometry.MakeRenderEngineGltfClient(params))
    if vtk:
        scene_graph.AddRenderer(
            "vtk", geometry.MakeRenderEngineVtk(geometry.RenderEngineVtkParams(backend="EGL"))
        )
    source = scene_graph.RegisterSource("test")
    shapes = [
        (geometry.Box(1.0, 0.8, 0.5), [0.2, 0.1, 3.0], 5),
        (geometry.Sphere(0.4), [-0.6, -0.3, 2.0], 305),
    ]
    for index, (shape, position, label) in enumerate(shapes):
        instance = geometry.GeometryInstance(RigidTransform(position), shape, f"g{index}")
        properties = geometry.PerceptionProperties()
        properties.AddProperty("label", "id", geometry.RenderLabel(label))
        properties.AddProperty("phong", "diffuse", geometry.Rgba(0.8, 0.3, 0.2, 1.0))
        instance.set_perception_properties(properties)
        scene_graph.RegisterAnchoredGeometry(source, instance)
    return scene_graph


def _render(scene_graph, renderer: str, depth_range: tuple[float, float] = (0.1, 9.0)):
    geometry = pytest.importorskip("pydrake.geometry")
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo

    context = scene_graph.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(context)
    core = geometry.RenderCameraCore(
        renderer,
        CameraInfo(W, H, 150.0, 130.0, 83.0, 57.0),
        geometry.ClippingRange(0.01, 10.0),
        RigidTransform(),
    )
    world = scene_graph.world_frame_id()
    depth_camera = geometry.DepthRenderCamera(core, geometry.DepthRange(*depth_range))
    depth = query.RenderDepthImage(depth_camera, world, RigidTransform())
    label = query.RenderLabelImage(geometry.ColorRenderCamera(core), world, RigidTransform())
    color = query.RenderColorImage(geometry.ColorRenderCamera(core), world, RigidTransform())
    return (
        np.array(depth.data, np.float32).reshape(H, W),
        np.array(label.data).reshape(H, W),
        np.array(color.data).reshape(H, W, 4),
    )


def test_pydrake_client_matches_vtk(service):
    pytest.importorskip("pydrake")
    try:
        scene_graph = _scene_graph(service.url, vtk=True)
        vtk_depth, vtk_label, _ = _render(scene_graph, "vtk")
    except RuntimeError as exc:  # no EGL here: the client alone
        pytest.skip(f"Drake's VTK renderer cannot start here: {exc}")
    depth, label, color = _render(scene_graph, "gltf")
    seen = np.isfinite(vtk_depth)
    assert 0.2 < seen.mean() < 0.9  # both objects and background are in view
    assert (np.isfinite(depth) == seen).all()
    np.testing.assert_allclose(depth[seen], vtk_depth[seen], atol=1e-4)
    assert (label[seen] == vtk_label[seen]).all()
    assert set(np.unique(label[seen]).tolist()) == {5, 305}
    assert color.shape == (H, W, 4) and (color[seen][:, 3] == 255).all()
    # a depth range that cuts both objects: 0 below min_depth, +inf beyond max_depth
    vtk_cut, _, _ = _render(scene_graph, "vtk", (1.8, 2.7))
    cut, _, _ = _render(scene_graph, "gltf", (1.8, 2.7))
    assert (vtk_cut == 0).sum() > 50 and (np.isinf(vtk_cut) & seen).sum() > 50
    assert ((cut == 0) == (vtk_cut == 0)).mean() > 0.995  # pixels on the 1.8 m boundary may differ
    assert ((np.isinf(cut)) == np.isinf(vtk_cut)).mean() > 0.995
    inside = np.isfinite(cut) & np.isfinite(vtk_cut) & (cut > 0) & (vtk_cut > 0)
    np.testing.assert_allclose(cut[inside], vtk_cut[inside], atol=1e-4)
