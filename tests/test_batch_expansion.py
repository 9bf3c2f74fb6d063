"""renderer/batch.py, the library's batch expansion: the turntable's eyes worked out by hand
for each axis, the deep merge of ``frames`` entries, automatic framing's orbit, errors and
limits named by their place."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.batch import check_batch, frame_count, frame_output, frame_settings
from renderer.errors import LimitError, SettingsError
from renderer.settings import Limits, RenderSettings, merge_settings


def turntable(camera: dict | None = None, **turntable) -> RenderSettings:
    raw = {"width": 40, "height": 20, "turntable": turntable}
    if camera is not None:
        raw["camera"] = camera
    return RenderSettings.model_validate(raw)


@pytest.mark.parametrize(
    ("axis", "eyes"),
    [
        ("y", [[0, 0, 2], [2, 0, 0], [0, 0, -2], [-2, 0, 0]]),
        ("z", [[2, 0, 0], [0, 2, 0], [-2, 0, 0], [0, -2, 0]]),
        ("x", [[0, 2, 0], [0, 0, 2], [0, -2, 0], [0, 0, -2]]),
    ],
)
def test_quarter_turns_about_each_axis_are_exact(axis, eyes):
    settings = turntable({"eye": [0, 0, 2], "yfov_deg": 30}, frames=4, axis=axis, elevation_deg=0)
    up = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}[axis]
    for k, eye in enumerate(eyes):
        frame = frame_settings(settings, k)
        assert frame.camera.eye == [float(v) for v in eye]  # exact, not 1e-16 off
        assert frame.camera.target == [0.0, 0.0, 0.0] and frame.camera.up == up
        assert frame.camera.yfov_deg == 30 and frame.turntable is None and frame.width == 40


def test_elevation_and_the_target_as_centre():
    """About +Y from the target (1, 2, 3) at distance 5, 30° up, frame 1 of 3 (120°):
    eye = c + 5·(cos 30°·sin 120°, sin 30°, cos 30°·cos 120°)."""
    settings = turntable({"eye": [1, 2, 8], "target": [1, 2, 3]}, frames=3, elevation_deg=30)
    eye = frame_settings(settings, 1).camera.eye
    c30, s30 = math.cos(math.radians(30)), 0.5
    expected = [1 + 5 * c30 * math.sin(math.radians(120)), 2 + 5 * s30, 3 + 5 * c30 * -0.5]
    np.testing.assert_allclose(eye, expected, rtol=0, atol=1e-12)


def test_automatic_framing_orbit_distance_and_clip():
    """Bounds (-1, -1, -1)..(1, 1, 1): r = √3, the 20 px-high frame's vertical fov (45°) is the
    smaller, d = r / sin 22.5° · 1.05; znear = d − 1.5 r, zfar = 2 (d + r)."""
    settings = turntable(frames=2, elevation_deg=0)
    bounds = (np.full(3, -1.0), np.full(3, 1.0))
    r = math.sqrt(3)
    d = r / math.sin(math.radians(22.5)) * 1.05
    first, second = (frame_settings(settings, k, bounds).camera for k in (0, 1))
    np.testing.assert_allclose(first.eye, [0, 0, d], atol=1e-12)
    np.testing.assert_allclose(second.eye, [0, 0, -d], atol=1e-12)
    assert first.znear == pytest.approx(d - 1.5 * r) and first.zfar == pytest.approx(2 * (d + r))
    given = turntable({"znear": 0.5, "auto": True}, frames=2)
    assert frame_settings(given, 0, bounds).camera.znear == 0.5  # given: kept
    with pytest.raises(SettingsError):
        frame_settings(settings, 0, None)  # nothing to draw


def test_frames_are_deep_merged_and_checked():
    settings = RenderSettings.model_validate(
        {
            "width": 64,
            "camera": {"eye": [0, 0, 3], "target": [0, 1, 0], "znear": 0.5},
            "frames": [{"camera": {"eye": [3, 0, 0]}}, {"shading": "flat", "width": 32}],
        }
    )
    assert frame_count(settings) == 2 and frame_output(12, "depth.exr") == "frames/0012/depth.exr"
    first = frame_settings(settings, 0)
    assert first.camera.eye == [3, 0, 0] and first.camera.target == [0, 1, 0]
    assert first.camera.znear == 0.5 and first.width == 64
    assert first.camera.model_fields_set == {"eye", "target", "znear"}  # "given" survives
    second = frame_settings(settings, 1)
    assert (second.shading, second.width, second.camera.eye) == ("flat", 32, [0, 0, 3])
    assert merge_settings({"a": {"b": 1, "c": [1]}}, {"a": {"c": [2]}, "d": 3}) == {
        "a": {"b": 1, "c": [2]},
        "d": 3,
    }
    check_batch(settings, Limits())
    with pytest.raises(LimitError) as info:
        check_batch(settings, Limits(max_batch_pixels=64 * 512))
    assert info.value.errors[0]["loc"] == ["settings", "frames"]
    bad = RenderSettings.model_validate({"frames": [{}, {"samples": 3, "width": 0}]})
    with pytest.raises(SettingsError) as info:
        check_batch(bad, Limits())
    assert [e["loc"] for e in info.value.errors] == [
        ["settings", "frames", 1, "width"],
        ["settings", "frames", 1, "samples"],
    ]


def test_a_compare_cell_is_one_render_not_a_batch():
    from renderer.compare import variant_settings

    base = RenderSettings(width=16, height=16)
    with pytest.raises(SettingsError) as info:
        variant_settings(base, [{"shading": "flat"}, {"turntable": {"frames": 2}}])
    assert info.value.errors[0]["loc"] == ["variants", 1, "turntable"]
    batch = RenderSettings.model_validate({"frames": [{}, {}]})
    with pytest.raises(SettingsError) as info:
        variant_settings(batch, [{"shading": "flat"}])
    assert info.value.errors[0]["loc"] == ["settings", "frames"]
