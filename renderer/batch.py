"""Batches: one request, several renders (README "Batches").

A batch is a :class:`~renderer.settings.RenderSettings` with ``frames`` (a list of partial
settings, each deep-merged over the batch's own settings) or ``turntable`` (the camera orbits
the scene). :func:`frame_settings` turns a batch and a frame index into that frame's plain
settings; the CLI and the service's workers both call it, so a frame renders the same bytes
wherever it runs. :func:`check_batch` validates every frame and the batch limits before any
work starts. Frame ``k``'s outputs are named ``frames/{k:04d}/<output>`` (:func:`frame_output`).

The turntable, exactly: with ``turntable = {frames: N, axis: a, elevation_deg: e}`` frame
``k`` looks at the orbit's centre ``c`` from

    eye_k = c + d · (cos e · (cos φ_k · u + sin φ_k · v) + sin e · a),   φ_k = 360° · k / N

with ``up = a`` and ``(u, v, a)`` right-handed: ``a = +Y``: ``u = +Z, v = +X`` (azimuth 0 is
from +Z, 90° from +X, as automatic framing's ``azimuth_deg``); ``a = +Z``: ``u = +X, v = +Y``;
``a = +X``: ``u = +Y, v = +Z``. The centre and the distance ``d``:

- a look-at camera (``camera.eye``): ``c = camera.target``, ``d = |eye − target|``; its
  projection, field of view, intrinsics and clip distances are kept;
- otherwise (no camera, ``camera.auto``; the scene's own cameras are not used): ``c`` is the
  centre of the scene's bounds and ``d`` automatic framing's distance (the bounding sphere,
  grown by ``camera.margin``, fills the smaller field of view of ``camera.yfov_deg``), with
  automatic framing's clip distances unless ``camera.znear`` / ``zfar`` are given;
- ``camera.gltf_camera`` is refused (a scene camera does not orbit).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from renderer.errors import LimitError, SettingsError
from renderer.settings import (
    CameraSettings,
    Limits,
    RenderSettings,
    check_limits,
    merge_settings,
)

BATCH_FIELDS = ("frames", "turntable")
"""The settings that make a batch (they apply to the whole batch, never to one frame)."""
NOT_PER_FRAME = (*BATCH_FIELDS, "outputs")
"""Settings a ``frames`` entry may not override (the outputs are the batch's)."""

# (u, v) of each orbit axis a: (u, v, a) right-handed, u the direction of azimuth 0
_ORBIT_BASES: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "y": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "z": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "x": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
}


def frame_count(settings: RenderSettings) -> int:
    """Frames the settings render: a batch's, else 1."""
    if settings.frames is not None:
        return len(settings.frames)
    if settings.turntable is not None:
        return settings.turntable.frames
    return 1


def frame_output(index: int, name: str) -> str:
    """The output name of frame ``index``'s ``name``: ``frames/0003/color.png``."""
    return f"frames/{index:04d}/{name}"


def _base(settings: RenderSettings) -> dict[str, Any]:
    """The batch's own settings as given (unset fields left out, so "given" survives)."""
    return settings.model_dump(mode="json", exclude_unset=True, exclude=set(BATCH_FIELDS))


def merged_frame(settings: RenderSettings, index: int, *, strict: bool = False) -> RenderSettings:
    """Frame ``index`` of a ``frames`` batch: its entry deep-merged over the batch's settings.

    Raises:
        SettingsError: the entry is not an object, overrides ``frames``, ``turntable`` or
            ``outputs``, or the merged settings are invalid; every location is
            ``["settings", "frames", index, ...]``.
    """
    assert settings.frames is not None
    loc: list[Any] = ["settings", "frames", index]
    entry = settings.frames[index]
    if not isinstance(entry, dict):
        raise SettingsError(loc, "a frame is an object of settings")
    refused = [name for name in NOT_PER_FRAME if name in entry]
    if refused:
        raise SettingsError(loc + [refused[0]], "is the batch's, not one frame's")
    try:
        return RenderSettings.model_validate(merge_settings(_base(settings), entry), strict=strict)
    except ValidationError as exc:
        errors = [
            {"loc": loc + list(e["loc"]), "msg": str(e["msg"]).removeprefix("Value error, ")}
            for e in exc.errors(include_url=False, include_context=False, include_input=False)
        ]
        first = errors[0]
        raise SettingsError(first["loc"], first["msg"], more=errors[1:]) from None


def check_batch(settings: RenderSettings, limits: Limits, *, strict: bool = False) -> None:
    """Validates every frame of a batch and the batch limits, before any work starts.

    Raises:
        SettingsError: a bad ``frames`` entry (``["settings", "frames", k, ...]``), a turntable
            with ``camera.gltf_camera``.
        LimitError: over ``max_frames`` (``["settings", "frames"]`` or
            ``["settings", "turntable", "frames"]``), over ``max_batch_pixels``, or a frame
            over a per-render limit (``["settings", "frames", k, "width"]``).
    """
    if not settings.is_batch:
        return
    count = frame_count(settings)
    where = ["settings", "frames"] if settings.frames is not None else ["settings", "turntable"]
    if count > limits.max_frames:
        loc = where if settings.frames is not None else where + ["frames"]
        raise LimitError(loc, f"{count} frames > max_frames {limits.max_frames}")
    if settings.turntable is not None:
        camera = settings.camera
        if camera is not None and camera.gltf_camera is not None:
            raise SettingsError(
                ["settings", "camera", "gltf_camera"],
                "a turntable orbits a look-at or automatic camera, not a scene's camera",
            )
        pixels = count * settings.width * settings.height
    else:
        pixels = 0
        for index in range(count):
            frame = merged_frame(settings, index, strict=strict)
            try:
                check_limits(frame, limits)
            except LimitError as exc:
                loc = ["settings", "frames", index, *exc.errors[0]["loc"][1:]]
                raise LimitError(loc, exc.errors[0]["msg"]) from None
            pixels += frame.width * frame.height
    if pixels > limits.max_batch_pixels:
        raise LimitError(
            where, f"{pixels} pixels in the batch > max_batch_pixels {limits.max_batch_pixels}"
        )


def batch_pixels(settings: RenderSettings) -> int:
    """width × height summed over the frames (of a checked batch; one render's otherwise)."""
    if settings.frames is None:
        return frame_count(settings) * settings.width * settings.height
    return sum(
        f.width * f.height for f in (merged_frame(settings, k) for k in range(len(settings.frames)))
    )


def orbit_eye(
    centre: np.ndarray, distance: float, axis: str, elevation_deg: float, azimuth_deg: float
) -> np.ndarray:
    """The turntable's eye (3,) float64 (module docstring)."""
    u, v, a = (np.array(e) for e in _ORBIT_BASES[axis])
    cos_phi, sin_phi = _cos_sin_deg(azimuth_deg)
    cos_el, sin_el = _cos_sin_deg(elevation_deg)
    direction = cos_el * (cos_phi * u + sin_phi * v) + sin_el * a
    return np.asarray(centre, np.float64) + distance * direction


def _cos_sin_deg(degrees: float) -> tuple[float, float]:
    """cos and sin of an angle in degrees, exact at the quarter turns (sin 180° is 0, not
    1.2e-16: a quarter-turn turntable's eyes are the axis-aligned points one would type)."""
    quarter, rest = divmod(degrees % 360.0, 90.0)
    if rest == 0.0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(quarter)]
    radians = math.radians(degrees)
    return math.cos(radians), math.sin(radians)


def turntable_camera(
    settings: RenderSettings, index: int, bounds: tuple[np.ndarray, np.ndarray] | None
) -> CameraSettings:
    """Frame ``index``'s look-at camera of a turntable batch (module docstring).

    Args:
        bounds: the scene's world bounds (min (3,), max (3,)); needed unless the batch's
            camera has an ``eye``.

    Raises:
        SettingsError: automatic framing of a scene with nothing to draw (``bounds`` None).
    """
    from renderer.pipeline.camera import framing_clip, framing_distance, framing_ymag

    turntable = settings.turntable
    assert turntable is not None
    camera = settings.camera or CameraSettings()
    azimuth = 360.0 * index / turntable.frames
    given = camera.model_dump(exclude_unset=True)
    for name in ("eye", "target", "up", "auto", "azimuth_deg", "elevation_deg", "margin"):
        given.pop(name, None)
    if camera.eye is not None:
        centre = np.asarray(camera.target, np.float64)
        distance = float(np.linalg.norm(np.asarray(camera.eye) - centre))
    else:
        if bounds is None:
            raise SettingsError(["scene"], "the scene has nothing to draw")
        aspect = settings.width / settings.height
        centre, radius, distance = framing_distance(
            *bounds, math.radians(camera.yfov_deg), aspect, camera.margin
        )
        znear, zfar = framing_clip(radius, distance)
        given.setdefault("znear", znear)
        given.setdefault("zfar", zfar)
        if camera.projection == "orthographic":
            given.setdefault("ymag", framing_ymag(radius, camera.margin, aspect))
    eye = orbit_eye(centre, distance, turntable.axis, turntable.elevation_deg, azimuth)
    up = list(_ORBIT_BASES[turntable.axis][2])
    return CameraSettings.model_validate(
        {**given, "eye": eye.tolist(), "target": centre.tolist(), "up": up}
    )


def frame_settings(
    settings: RenderSettings,
    index: int,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> RenderSettings:
    """The plain settings of frame ``index`` of a batch (no ``frames``, no ``turntable``).

    ``bounds``: the scene's world bounds, for a turntable with automatic framing.
    """
    if settings.frames is not None:
        return merged_frame(settings, index)
    assert settings.turntable is not None
    camera = turntable_camera(settings, index, bounds)
    base = _base(settings)
    base["camera"] = camera.model_dump(mode="json", exclude_unset=True)
    return RenderSettings.model_validate(base)


def scene_frame_settings(settings: RenderSettings, index: int, scene: Any) -> RenderSettings:
    """:func:`frame_settings` for a loaded scene (its bounds computed only when needed)."""
    bounds = None
    if settings.turntable is not None and (settings.camera is None or settings.camera.eye is None):
        from renderer.pipeline.camera import scene_bounds

        bounds = scene_bounds(scene)
    return frame_settings(settings, index, bounds)
