"""camera: {"auto": true, "azimuth_deg", "elevation_deg", "margin"}: the eye worked out by
hand from the bounding sphere, the direction and the field of view; and what a render sees."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from renderer.loading import load_scene_document
from renderer.pipeline.camera import resolve_camera
from renderer.render import render
from renderer.settings import RenderSettings

# A unit cube at (1, 2, 3): bounds centre (1, 2, 3), bounding-sphere radius √3 / 2.
CUBE = {"meshes": [{"type": "cube", "size": 1, "translation": [1, 2, 3]}]}
CENTRE = np.array([1.0, 2.0, 3.0])
RADIUS = math.sqrt(3) / 2


def eye_by_hand(azimuth, elevation, margin, yfov_deg=45.0, aspect=1.0):
    half = math.radians(yfov_deg) / 2
    half = min(half, math.atan(math.tan(half) * aspect))  # the smaller field of view
    distance = RADIUS / math.sin(half) * (1 + margin)
    a, e = math.radians(azimuth), math.radians(elevation)
    direction = [math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)]
    return CENTRE + distance * np.array(direction)


@pytest.mark.parametrize(
    ("camera", "size", "expected"),
    [
        ({"auto": True}, (64, 64), eye_by_hand(45, 30, 0.05)),  # the 3/4 default
        (
            {"auto": True, "azimuth_deg": 90, "elevation_deg": 0, "margin": 0},
            (64, 64),
            eye_by_hand(90, 0, 0),
        ),
        (
            {"azimuth_deg": -30, "elevation_deg": 60, "margin": 0.5, "yfov_deg": 30},
            (80, 40),
            eye_by_hand(-30, 60, 0.5, 30, 2.0),
        ),
        (
            {"auto": True, "azimuth_deg": 0, "elevation_deg": 0},
            (40, 80),  # portrait: x fov
            eye_by_hand(0, 0, 0.05, 45, 0.5),
        ),
    ],
)
def test_auto_eye_is_the_one_worked_out_by_hand(camera, size, expected):
    scene = load_scene_document(CUBE)
    settings = RenderSettings(width=size[0], height=size[1], camera=camera)
    view = resolve_camera(scene, settings)
    np.testing.assert_allclose(view.eye, expected, atol=1e-9)
    np.testing.assert_allclose(
        view.forward, (CENTRE - expected) / np.linalg.norm(CENTRE - expected), atol=1e-9
    )


def test_auto_overrides_the_scene_camera_and_a_camera_without_eye_frames():
    scene = load_scene_document({**CUBE, "camera": {"eye": [0, 0, 9], "target": [0, 0, 0]}})
    view = resolve_camera(scene, RenderSettings(camera={"auto": True, "azimuth_deg": 90}))
    np.testing.assert_allclose(view.eye, eye_by_hand(90, 30, 0.05), atol=1e-9)
    view = resolve_camera(scene, RenderSettings(camera={"yfov_deg": 45}))  # no eye: auto
    np.testing.assert_allclose(view.eye, eye_by_hand(45, 30, 0.05), atol=1e-9)


def test_auto_sees_the_face_it_looks_at_and_fits_the_frame():
    """From +X the cube shows its +X face (normal (1, 0, 0) at the centre); from straight
    above, its top; with margin 0 the bounding sphere touches the frame, so the cube (inside
    it) covers the centre but no border pixel."""
    scene = load_scene_document(CUBE)
    for camera, normal in [
        ({"auto": True, "azimuth_deg": 90, "elevation_deg": 0, "margin": 0}, [1, 0, 0]),
        ({"auto": True, "azimuth_deg": 0, "elevation_deg": 90, "margin": 0}, [0, 1, 0]),
        ({"auto": True, "azimuth_deg": 180, "elevation_deg": -90, "margin": 0}, [0, -1, 0]),
    ]:
        result = render(scene, RenderSettings(width=64, height=64, camera=camera))
        np.testing.assert_allclose(result.normals[32, 32], normal, atol=1e-5)
        covered = np.isfinite(result.depth)
        assert covered[20:44, 20:44].all()
        assert not covered[0].any() and not covered[-1].any()
        assert not covered[:, 0].any() and not covered[:, -1].any()


@pytest.mark.parametrize(
    "camera",
    [
        {"auto": True, "eye": [0, 0, 3]},
        {"auto": True, "target": [1, 0, 0]},
        {"eye": [0, 0, 3], "azimuth_deg": 10},
        {"auto": True, "elevation_deg": 91},
        {"auto": False},
    ],
)
def test_contradictions_are_refused(camera):
    with pytest.raises(ValidationError):
        RenderSettings(camera=camera)


def test_auto_settings_survive_a_dump_round_trip():
    """The service hands settings to its workers as a full dump (every field set)."""
    for camera in ({"auto": True, "azimuth_deg": 10}, {"eye": [0, 0, 3]}, {"yfov_deg": 30}):
        settings = RenderSettings(camera=camera)
        again = RenderSettings.model_validate(settings.model_dump(mode="json"))
        assert again.camera == settings.camera
