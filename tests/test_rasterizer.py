"""Scan conversion, depth and visibility, checked against analytic geometry."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.pipeline.camera import resolve_camera
from renderer.pipeline.clip import clip_triangles, guard_band
from renderer.pipeline.geometry import gather_geometry, to_clip
from renderer.pipeline.rasterize import coverage_count, setup_triangles
from renderer.render import render
from renderer.scene.model import Material, Mesh, Node, Scene
from renderer.scene.primitives import icosphere
from renderer.settings import RenderSettings
from tests.helpers import camera_at_origin, jittered_grid, mesh_scene, pixel_rays, unlit

BIG_QUAD = np.array([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], np.float32)
QUAD_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def test_facing_plane_depth_is_exactly_its_distance():
    for distance in (0.5, 3.0, 7.25, 120.0):
        scene = mesh_scene(BIG_QUAD * distance + [0, 0, -distance], QUAD_FACES, material=unlit())
        settings = RenderSettings(width=97, height=64, camera=camera_at_origin(90))
        result = render(scene, settings)
        assert np.all(result.depth == np.float32(distance))
        assert np.all(result.triangle_ids >= 0)


def test_tilted_plane_depth_matches_ray_plane_intersection():
    # Plane through (0, 0, -5) with normal n: n·p = n·p0; camera at the origin looking down -Z.
    n = np.array([0.3, -0.5, 0.81])
    n /= np.linalg.norm(n)
    p0 = np.array([0.0, 0.0, -5.0])
    u = np.cross(n, [0, 0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    corners = np.array([p0 + 30 * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    # Orient the quad to face the camera (counter-clockwise seen from the origin).
    if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), -p0) < 0:
        corners = corners[::-1]
    scene = mesh_scene(corners, QUAD_FACES, material=unlit())
    w, h, fov = 160, 120, 50.0
    result = render(
        scene, RenderSettings(width=w, height=h, camera=camera_at_origin(fov), cull_backfaces=True)
    )
    rays = pixel_rays(w, h, fov)
    t = np.dot(n, p0) / (rays @ n)  # ray p = t·d with d_z = -1, so the view depth is t
    assert np.all(np.isfinite(result.depth))
    rel = np.abs(result.depth - t) / t
    assert rel.max() < 1e-5


def test_sphere_covers_its_analytic_projected_area():
    radius, distance, fov, size = 1.0, 4.0, 40.0, 400
    prim = icosphere(radius, 5)
    scene = mesh_scene(
        prim.positions + np.float32([0, 0, -distance]), prim.indices, material=unlit()
    )
    result = render(scene, RenderSettings(width=size, height=size, camera=camera_at_origin(fov)))
    covered = int((result.triangle_ids >= 0).sum())
    # The silhouette of a sphere on the optical axis is a circle of angular radius asin(r/D).
    r_px = np.tan(np.arcsin(radius / distance)) / np.tan(np.radians(fov) / 2) * size / 2
    assert covered == pytest.approx(np.pi * r_px**2, rel=0.01)


def _setup_for(scene: Scene, settings: RenderSettings):
    g = gather_geometry(scene)
    cam = resolve_camera(scene, settings)
    clip = to_clip(g.positions, cam.view, cam.projection)
    tris = clip_triangles(clip, g.faces, guard_band(settings.width, settings.height))
    return setup_triangles(tris, settings.width, settings.height, True)


def test_jittered_grid_covers_every_pixel_exactly_once():
    scene = jittered_grid(7)
    for size in ((128, 128), (211, 97)):
        settings = RenderSettings(width=size[0], height=size[1], camera=camera_at_origin(90))
        counts = coverage_count(_setup_for(scene, settings))
        assert counts.min() == 1 and counts.max() == 1


def test_closed_mesh_front_faces_cover_once():
    prim = icosphere(1.0, 3)
    scene = mesh_scene(prim.positions + np.float32([0.1, 0.05, -3]), prim.indices)
    settings = RenderSettings(width=150, height=150, camera=camera_at_origin(60))
    counts = coverage_count(_setup_for(scene, settings))
    # Seen from outside, a closed mesh covers each pixel 0 or 2 times (a front and a back face).
    assert set(np.unique(counts)) == {0, 2}


def _two_crossing_triangles() -> Scene:
    # Triangle A tilts through triangle B: A is in front on the left, behind on the right.
    a = np.array([[-1, -1, -2], [1, -1, -4], [0, 1, -3]], np.float32)
    b = np.array([[-1, -0.8, -3], [1, -0.8, -3], [0, 0.9, -3]], np.float32)
    prims = []
    for p in (a, b):
        from renderer.scene.model import Primitive

        prims.append(Primitive(positions=p, indices=np.array([[0, 1, 2]]), material=len(prims)))
    scene = Scene(
        meshes=[Mesh(primitives=[prims[0]]), Mesh(primitives=[prims[1]])],
        materials=[unlit((1, 0, 0)), unlit((0, 0, 1))],
        nodes=[Node(mesh=0), Node(mesh=1)],
        roots=[0, 1],
    )
    return scene


def test_zbuffer_resolves_intersection_per_pixel_and_painter_per_triangle():
    scene = _two_crossing_triangles()
    cam = camera_at_origin(60)
    z = render(scene, RenderSettings(width=120, height=120, camera=cam))
    p = render(scene, RenderSettings(width=120, height=120, camera=cam, visibility="painter"))
    both = z.labels > 0
    row = 70
    cols = np.flatnonzero(both[row])
    left, right = z.labels[row, cols[5]], z.labels[row, cols[-5]]
    assert (left, right) == (1, 2)  # A nearer on the left, B nearer on the right
    # Expected per pixel: the label with the smaller analytic depth along the pixel's ray.
    rays = pixel_rays(120, 120, 60)

    def plane_depth(tri):
        nrm = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        return np.dot(nrm, tri[0]) / (rays @ nrm)

    ta = plane_depth(np.array([[-1, -1, -2], [1, -1, -4], [0, 1, -3]], float))
    tb = np.full((120, 120), 3.0)
    overlap = (z.labels > 0) & (z.triangle_ids >= 0)
    # Only where both triangles cover the pixel (coverage of each from painter-free renders).
    only_a = render(
        Scene(meshes=scene.meshes, materials=scene.materials, nodes=[Node(mesh=0)], roots=[0]),
        RenderSettings(width=120, height=120, camera=cam),
    )
    only_b = render(
        Scene(meshes=scene.meshes, materials=scene.materials, nodes=[Node(mesh=1)], roots=[0]),
        RenderSettings(width=120, height=120, camera=cam),
    )
    both_cover = (only_a.labels > 0) & (only_b.labels > 0)
    margin = np.abs(ta - tb) > 1e-3
    expected = np.where(ta < tb, 1, 2)
    assert np.array_equal(
        z.labels[both_cover & margin & overlap], expected[both_cover & margin & overlap]
    )
    # Painter: B's farthest vertex (3) is nearer than A's (4), so B is drawn last and wins
    # every shared pixel, even where A is in front.
    assert np.all(p.labels[both_cover] == 2)


def test_ground_plane_passing_behind_the_camera():
    ground = np.array(
        [[-200, -1, -200], [200, -1, -200], [200, -1, 200], [-200, -1, 200]], np.float32
    )
    faces = np.array([[0, 2, 1], [0, 3, 2]])  # facing +Y
    scene = mesh_scene(ground, faces, material=unlit())
    w, h, fov = 160, 120, 60.0
    cam = {
        "eye": [0, 0, 0],
        "target": [0, -0.2, -1],
        "up": [0, 1, 0],
        "yfov_deg": fov,
        "zfar": 10000,
    }
    result = render(scene, RenderSettings(width=w, height=h, camera=cam))
    # Analytic: rays through pixel centres in world space, hit y = -1 where d_y < 0.
    settings = RenderSettings(width=w, height=h, camera=cam)
    view = resolve_camera(scene, settings).view
    rays_world = pixel_rays(w, h, fov) @ view[:3, :3]  # camera → world (orthonormal)
    t = -1.0 / rays_world[..., 1]
    hit = (rays_world[..., 1] < 0) & (t * np.linalg.norm(rays_world, axis=-1) < 200 * 1.2)
    cam_fwd = -view[2, :3]
    depth = t * (rays_world @ cam_fwd)
    inside = hit & (np.abs(t[..., None] * rays_world)[..., [0, 2]].max(-1) < 199)
    assert np.array_equal(result.triangle_ids[inside] >= 0, np.ones(inside.sum(), bool))
    assert np.all(result.triangle_ids[rays_world[..., 1] > 0] == -1)
    rel = np.abs(result.depth[inside] - depth[inside]) / depth[inside]
    assert rel.max() < 1e-4


def test_degenerate_triangles_are_skipped():
    positions = np.array([[-1, -1, -3], [1, -1, -3], [0, 1, -3], [0, 0, -3]], np.float32)
    faces = np.array([[0, 1, 2], [3, 3, 3], [0, 1, 1]])
    result = render(
        mesh_scene(positions, faces, material=unlit()),
        RenderSettings(width=64, height=64, camera=camera_at_origin(60)),
    )
    assert set(np.unique(result.triangle_ids)) == {-1, 0}


def test_orthographic_depth_and_extent():
    scene = mesh_scene(
        np.array([[-1, -1, -4], [1, -1, -4], [1, 1, -4], [-1, 1, -4]], np.float32),
        QUAD_FACES,
        material=unlit(),
    )
    cam = camera_at_origin(projection="orthographic", ymag=2.0)
    result = render(scene, RenderSettings(width=64, height=64, camera=cam))
    covered = result.triangle_ids >= 0
    # The quad spans half of each axis: exactly the middle 32 × 32 pixels.
    assert covered.sum() == 32 * 32 and covered[16:48, 16:48].all()
    assert np.all(result.depth[covered] == np.float32(4.0))


def test_pinhole_intrinsics_project_like_opencv():
    # A small square centred on camera-space point X = (0.5, -0.25, -2) (OpenCV: X=0.5, Y=0.25,
    # Z=2) must be centred on u = fx·X/Z + cx, v = fy·Y/Z + cy.
    fx, fy, cx, cy = 100.0, 120.0, 70.0, 40.0
    c = np.array([0.5, -0.25, -2.0])
    s = 0.0512
    quad = np.array([c + [-s, -s, 0], c + [s, -s, 0], c + [s, s, 0], c + [-s, s, 0]], np.float32)
    cam = camera_at_origin(fx=fx, fy=fy, cx=cx, cy=cy)
    result = render(
        mesh_scene(quad, QUAD_FACES, material=unlit()),
        RenderSettings(width=160, height=90, camera=cam),
    )
    ys, xs = np.nonzero(result.triangle_ids >= 0)
    u, v = fx * 0.5 / 2 + cx, fy * 0.25 / 2 + cy
    assert (xs + 0.5).mean() == pytest.approx(u, abs=0.05)
    assert (ys + 0.5).mean() == pytest.approx(v, abs=0.05)
    assert xs.max() - xs.min() + 1 == 6 and ys.max() - ys.min() + 1 == 6


def test_supersampled_alpha_sums_to_the_covered_area():
    # A triangle with vertices at known pixel positions (camera: ortho, 1 unit = 1 pixel).
    w = h = 64
    pts = np.array([[5.3, 7.1], [58.2, 12.9], [20.7, 55.4]])
    positions = np.array([[x - w / 2, h / 2 - y, -1.0] for x, y in pts], np.float32)
    cam = camera_at_origin(projection="orthographic", ymag=h / 2)
    e1, e2 = pts[1] - pts[0], pts[2] - pts[0]
    area = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
    scene = mesh_scene(positions, np.array([[0, 2, 1]]), material=unlit())
    result = render(scene, RenderSettings(width=w, height=h, camera=cam, samples=16))
    alpha = result.color[..., 3]
    fractional = (alpha > 0) & (alpha < 1)
    assert fractional.sum() > 100
    assert alpha.sum() == pytest.approx(area, rel=0.003)
    plain = render(scene, RenderSettings(width=w, height=h, camera=cam))
    assert set(np.unique(plain.color[..., 3])) == {0.0, 1.0}


def test_geometry_behind_the_camera_is_clipped_not_mirrored():
    # A triangle entirely behind the camera must not appear; one crossing the eye plane must be
    # cut at znear and still cover the pixels in front.
    behind = np.array([[-1, -1, 3], [1, -1, 3], [0, 1, 3]], np.float32)
    result = render(
        mesh_scene(behind, np.array([[0, 1, 2]]), material=unlit()),
        RenderSettings(width=32, height=32, camera=camera_at_origin(60)),
    )
    assert (result.triangle_ids >= 0).sum() == 0
    crossing = np.array([[-5, -6, 5], [5, -6, 5], [0, 4, -5]], np.float32)
    result = render(
        mesh_scene(crossing, np.array([[0, 1, 2]]), material=unlit()),
        RenderSettings(width=32, height=32, camera=camera_at_origin(60)),
    )
    covered = result.triangle_ids >= 0
    assert covered.sum() > 0
    assert np.all(result.depth[covered] >= 0.01 * (1 - 1e-6))


def test_material_double_sided_culling():
    quad_back = BIG_QUAD[[0, 3, 2, 1]] + np.float32([0, 0, -3])  # faces away
    single = mesh_scene(quad_back, QUAD_FACES, material=Material(unlit=True))
    double = mesh_scene(quad_back, QUAD_FACES, material=Material(unlit=True, double_sided=True))
    cam = camera_at_origin(60)
    s = RenderSettings(width=16, height=16, camera=cam, cull_backfaces=True)
    assert (render(single, s).triangle_ids >= 0).sum() == 0
    assert (render(double, s).triangle_ids >= 0).sum() == 256
    assert (
        render(single, RenderSettings(width=16, height=16, camera=cam)).triangle_ids >= 0
    ).sum() == 256


def test_interpolated_attributes_and_derivatives_match_the_ray_hit():
    from renderer.pipeline.interpolate import interpolate, interpolate_derivatives
    from renderer.pipeline.rasterize import rasterize

    # A tilted quad; the attribute is the camera-space position itself (linear in space).
    corners = np.array([[-3, -2, -3], [3, -2, -7], [3, 2, -7], [-3, 2, -3]], np.float32)
    for faces in (QUAD_FACES, QUAD_FACES[:, [0, 2, 1]]):  # front and back facing
        scene = mesh_scene(corners, faces, material=unlit())
        w, h, fov = 64, 48, 70.0
        settings = RenderSettings(width=w, height=h, camera=camera_at_origin(fov))
        setup = _setup_for(scene, settings)
        vis = rasterize(setup, 0, h, derivatives=True)
        p = interpolate(corners, scene.meshes[0].primitives[0].indices, vis)
        rays = pixel_rays(w, h, fov).reshape(-1, 3)[vis.pixel]
        expected = rays * vis.depth[:, None].astype(np.float64)
        assert np.abs(p - expected).max() < 1e-4
        # d(position)/dx by finite differences of the analytic hit point along the pixel row.
        dx, _ = interpolate_derivatives(corners, scene.meshes[0].primitives[0].indices, vis)
        n = np.cross(corners[1] - corners[0], corners[3] - corners[0]).astype(np.float64)
        d0 = np.dot(n, corners[0])
        tan = np.tan(np.radians(fov) / 2)
        step = np.array([2 * tan * (w / h) / w, 0, 0])
        nxt = rays + step
        hit_next = nxt * (d0 / (nxt @ n))[:, None]
        hit = rays * (d0 / (rays @ n))[:, None]
        fd = hit_next - hit  # forward difference over one pixel
        centred = np.abs(dx - fd).max() / np.abs(fd).max()
        assert centred < 0.05
        affine = rasterize(setup, 0, h, perspective_correct=False)
        pa = interpolate(corners, scene.meshes[0].primitives[0].indices, affine)
        assert np.abs(pa - expected).max() > 0.05  # affine interpolation visibly differs


def test_one_kernel_thread_and_two_draw_the_same_frame():
    from renderer.scene.native import load_native

    doc = {
        "meshes": [
            {"type": "sphere", "segments": 64, "rings": 32},
            {"type": "plane", "size": 8, "translation": [0, -1, 0]},
        ],
        "lights": [{"type": "point", "position": [2, 3, 2], "intensity": 9}],
        "camera": {"eye": [0, 1, 4], "target": [0, 0, 0]},
    }
    settings = RenderSettings(width=256, height=1100)
    one = render(load_native(doc), settings, threads=1, kernels="numba")
    two = render(load_native(doc), settings, threads=2, kernels="numba")
    for name in ("color", "depth", "normals", "labels", "triangle_ids"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name


def test_painter_fails_on_cyclic_overlap_where_the_zbuffer_does_not():
    # Three long strips, each lying over the next and under the previous (the classic cycle):
    # no back-to-front order exists, so some overlap region must come out wrong in painter mode.
    from renderer.scene.model import Primitive

    strips = []
    for k in range(3):
        angle = 2 * np.pi * k / 3
        d = np.array([np.cos(angle), np.sin(angle)])
        n = np.array([-d[1], d[0]])
        a, b = -1.2 * d, 1.2 * d
        # Depth rises along the strip: near at its start, far at its end.
        pts = [a - 0.25 * n, b - 0.25 * n, b + 0.25 * n, a + 0.25 * n]
        zs = [-3.0, -3.6, -3.6, -3.0]
        strips.append(np.array([[p[0], p[1], z] for p, z in zip(pts, zs, strict=True)], np.float32))
    prims = [
        Primitive(positions=p, indices=np.array([[0, 1, 2], [0, 2, 3]]), material=i)
        for i, p in enumerate(strips)
    ]
    scene = Scene(
        meshes=[Mesh(primitives=[p]) for p in prims],
        materials=[unlit((1, 0, 0)), unlit((0, 1, 0)), unlit((0, 0, 1))],
        nodes=[Node(mesh=i) for i in range(3)],
        roots=[0, 1, 2],
    )
    cam = camera_at_origin(60)
    z = render(scene, RenderSettings(width=160, height=160, camera=cam))
    p = render(scene, RenderSettings(width=160, height=160, camera=cam, visibility="painter"))
    # The z-buffer's nearest depth is the true minimum: painter's depth at some shared pixels
    # is farther (a farther strip drawn last), which is the classic failure.
    covered = z.labels > 0
    assert np.all(z.depth[covered] <= p.depth[covered])
    wrong = (p.depth[covered] > z.depth[covered] + 1e-4).sum()
    assert wrong > 50


def test_automatic_framing_shows_the_whole_scene():
    from renderer.scene.native import load_native

    for offset, size in (([0, 0, 0], 1.0), ([100, -40, 7], 30.0), ([0, 0, 0], 0.001)):
        doc = {
            "meshes": [
                {"type": "cube", "size": size, "translation": offset},
                {
                    "type": "sphere",
                    "radius": size / 2,
                    "translation": [offset[0] + size, offset[1], offset[2]],
                },
            ]
        }
        result = render(load_native(doc), RenderSettings(width=120, height=90))
        covered = result.triangle_ids >= 0
        assert covered.mean() > 0.05
        # Nothing is cut by the frame's border: the border rows and columns stay empty.
        assert not covered[0].any() and not covered[-1].any()
        assert not covered[:, 0].any() and not covered[:, -1].any()
