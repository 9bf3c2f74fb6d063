"""Cameras: look-at view matrices, projections (perspective, orthographic, pinhole intrinsics)
and automatic framing, resolved from the settings, the scene's cameras or the scene's bounds.

Conventions: camera space looks down -Z with +Y up (glTF); clip space is OpenGL's
(-w ≤ x, y, z ≤ w); NDC y points up and the viewport flips it so that row 0 is the top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.errors import SceneError, SettingsError
from renderer.scene.model import Camera, Scene
from renderer.settings import CameraProjection, CameraSettings, RenderSettings


@dataclass(frozen=True)
class ViewCamera:
    """A camera ready for the vertex stage.

    Attributes:
        view: (4, 4) float64 world → camera matrix.
        projection: (4, 4) float64 camera → clip matrix.
        kind: ``perspective`` (w = view depth) or ``orthographic`` (w = 1).
        znear, zfar: clip distances along the viewing axis (zfar may be inf).
        eye: (3,) world position of the camera.
        forward: (3,) unit world viewing direction.
    """

    view: np.ndarray
    projection: np.ndarray
    kind: CameraProjection
    znear: float
    zfar: float
    eye: np.ndarray
    forward: np.ndarray


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray, loc: list) -> np.ndarray:
    """The (4, 4) camera → world matrix of a camera at ``eye`` looking at ``target``.

    Raises:
        SettingsError: eye == target (at ``loc + ["eye"]``), or ``up`` zero-length or parallel
            to the viewing direction (at ``loc + ["up"]``).
    """
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    forward = target - eye
    distance = np.linalg.norm(forward)
    if not distance > 1e-12:
        raise SettingsError(loc + ["eye"], "eye and target are the same point")
    forward /= distance
    up_norm = np.linalg.norm(up)
    if not up_norm > 1e-12:
        raise SettingsError(loc + ["up"], "up has zero length")
    right = np.cross(forward, up / up_norm)
    right_norm = np.linalg.norm(right)
    if right_norm < 1e-9:
        raise SettingsError(loc + ["up"], "up is parallel to the viewing direction")
    right /= right_norm
    true_up = np.cross(right, forward)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, true_up, -forward, eye
    return m


def perspective_matrix(yfov: float, aspect: float, znear: float, zfar: float) -> np.ndarray:
    """OpenGL perspective projection; ``zfar = inf`` gives the infinite-far form."""
    f = 1.0 / np.tan(yfov / 2.0)
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1], p[3, 2] = f / aspect, f, -1.0
    if np.isfinite(zfar):
        p[2, 2] = (zfar + znear) / (znear - zfar)
        p[2, 3] = 2.0 * zfar * znear / (znear - zfar)
    else:
        p[2, 2], p[2, 3] = -1.0, -2.0 * znear
    return p


def intrinsics_matrix(
    fx: float, fy: float, cx: float, cy: float, width: int, height: int, znear: float, zfar: float
) -> np.ndarray:
    """Projection of OpenCV pinhole intrinsics in pixels (u = fx·X/Z + cx, pixel centres at +0.5)
    for a camera looking down -Z, +Y up, so that the viewport maps NDC back to (u, v)."""
    p = perspective_matrix(np.pi / 2, 1.0, znear, zfar)
    p[0, 0], p[0, 2] = 2.0 * fx / width, 1.0 - 2.0 * cx / width
    p[1, 1], p[1, 2] = 2.0 * fy / height, -(1.0 - 2.0 * cy / height)
    return p


def orthographic_matrix(xmag: float, ymag: float, znear: float, zfar: float) -> np.ndarray:
    """OpenGL orthographic projection of the box |x| ≤ xmag, |y| ≤ ymag, znear ≤ -z ≤ zfar."""
    p = np.eye(4)
    p[0, 0], p[1, 1] = 1.0 / xmag, 1.0 / ymag
    p[2, 2] = 2.0 / (znear - zfar)
    p[2, 3] = (zfar + znear) / (znear - zfar)
    return p


def scene_bounds(scene: Scene) -> tuple[np.ndarray, np.ndarray] | None:
    """World-space axis-aligned bounds (min (3,), max (3,)) of everything drawn, or None."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for draw in scene.instanced_draws():
        p = draw.primitive.positions
        if p.shape[0] == 0:
            continue
        plo, phi = p.min(axis=0).astype(np.float64), p.max(axis=0).astype(np.float64)
        corners = np.array(np.meshgrid(*zip(plo, phi, strict=True), indexing="ij")).reshape(3, -1)
        world = draw.worlds[:, :3, :3] @ corners + draw.worlds[:, :3, 3:4]  # (N, 3, 8)
        lo = np.minimum(lo, world.min(axis=(0, 2)))
        hi = np.maximum(hi, world.max(axis=(0, 2)))
    return (lo, hi) if np.all(np.isfinite(lo)) else None


def auto_direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """The unit direction from the target to the eye: azimuth about +Y from +Z towards +X,
    elevation above the horizon."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])


def frame_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    yfov: float,
    aspect: float,
    azimuth_deg: float = 0.0,
    elevation_deg: float = 0.0,
    margin: float = 0.05,
) -> tuple[np.ndarray, float, float, float]:
    """Automatic framing: a camera looking at the bounds' centre from the direction
    (``azimuth_deg``, ``elevation_deg``) that sees their bounding sphere grown by ``margin``
    (a fraction of its radius) within the smaller of the two fields of view.

    Returns:
        (camera → world (4, 4), yfov, znear, zfar).
    """
    centre, radius, distance = framing_distance(lo, hi, yfov, aspect, margin)
    direction = auto_direction(azimuth_deg, elevation_deg)
    up = np.array([0.0, 1.0, 0.0])
    if abs(direction[1]) > 1.0 - 1e-9:  # straight above or below: up is the azimuth's -Z
        az = np.radians(azimuth_deg)
        up = -np.sign(direction[1]) * np.array([np.sin(az), 0.0, np.cos(az)])
    eye = centre + direction * distance
    pose = look_at(eye, centre, up, ["settings", "camera"])
    return pose, yfov, *framing_clip(radius, distance)


def framing_distance(
    lo: np.ndarray, hi: np.ndarray, yfov: float, aspect: float, margin: float = 0.05
) -> tuple[np.ndarray, float, float]:
    """Automatic framing's (centre (3,), bounding-sphere radius, eye distance) for bounds
    ``lo``, ``hi`` (3,) and a vertical field of view ``yfov`` (radians): the sphere grown by
    ``margin`` fills the smaller field of view."""
    centre = (np.asarray(lo, np.float64) + np.asarray(hi, np.float64)) / 2.0
    radius = max(float(np.linalg.norm(np.asarray(hi) - np.asarray(lo))) / 2.0, 1e-6)
    half_fov = min(yfov, 2.0 * np.arctan(np.tan(yfov / 2.0) * aspect)) / 2.0
    return centre, radius, float(radius / np.sin(half_fov) * (1.0 + margin))


def framing_clip(radius: float, distance: float) -> tuple[float, float]:
    """Automatic framing's (znear, zfar) around a bounding sphere seen from ``distance``."""
    return max(distance - radius * 1.5, radius * 1e-3), (distance + radius) * 2.0


def framing_ymag(radius: float, margin: float, aspect: float) -> float:
    """Automatic framing's orthographic half height for a bounding sphere of ``radius``."""
    return radius * (1.0 + margin) * max(1.0, 1.0 / aspect)


def resolve_camera(scene: Scene, settings: RenderSettings) -> ViewCamera:
    """The camera to render with: the settings' camera, else the scene's first camera, else
    automatic framing of the scene's bounds (README "Settings": ``camera``).

    Raises:
        SettingsError: a degenerate look-at camera, a missing ``gltf_camera``, an orthographic
            camera without ``ymag``.
    """
    width, height = settings.width, settings.height
    aspect = width / height
    cam = settings.camera
    loc = ["settings", "camera"]
    if cam is not None and cam.is_auto:
        return _auto_camera(scene, settings, cam)
    if cam is not None and cam.gltf_camera is None:
        return look_at_camera(cam, width, height, loc)

    if cam is not None:
        found = scene.camera_by_index(cam.gltf_camera)
        if found is None:
            raise SettingsError(
                loc + ["gltf_camera"], f"the scene has no camera {cam.gltf_camera} on a node"
            )
    else:
        cameras = scene.world_cameras()
        found = cameras[0] if cameras else None

    if found is None:
        bounds = scene_bounds(scene)
        if bounds is None:
            raise SceneError(["scene"], "the scene has nothing to draw")
        pose, yfov, znear, zfar = frame_bounds(*bounds, np.radians(45.0), aspect)
        return _view_camera(
            pose, perspective_matrix(yfov, aspect, znear, zfar), "perspective", znear, zfar
        )

    camera, pose = found
    pose = _orthonormal_pose(pose)
    return _scene_camera(camera, pose, settings)


def look_at_camera(cam: CameraSettings, width: int, height: int, loc: list) -> ViewCamera:
    """A look-at camera (``eye``, ``target``, ``up``) of an image ``width`` × ``height``:
    perspective ``yfov_deg``, orthographic ``ymag`` or pinhole intrinsics (the main camera
    and the projectors share it).

    Raises:
        SettingsError (loc = ``loc`` + field): a degenerate look-at, orthographic without ymag.
    """
    aspect = width / height
    pose = look_at(np.array(cam.eye), np.array(cam.target), np.array(cam.up), loc)
    znear, zfar = cam.znear, cam.zfar
    if cam.fx is not None:
        proj = intrinsics_matrix(cam.fx, cam.fy, cam.cx, cam.cy, width, height, znear, zfar)
        kind = "perspective"
    elif cam.projection == "orthographic":
        if cam.ymag is None:
            raise SettingsError(loc + ["ymag"], "an orthographic camera needs ymag")
        proj = orthographic_matrix(cam.ymag * aspect, cam.ymag, znear, zfar)
        kind = "orthographic"
    else:
        proj = perspective_matrix(np.radians(cam.yfov_deg), aspect, znear, zfar)
        kind = "perspective"
    return _view_camera(pose, proj, kind, znear, zfar)


def _auto_camera(scene: Scene, settings: RenderSettings, cam) -> ViewCamera:  # noqa: ANN001
    """``camera: {"auto": true, "azimuth_deg", "elevation_deg", "margin"}``."""
    aspect = settings.width / settings.height
    bounds = scene_bounds(scene)
    if bounds is None:
        raise SceneError(["scene"], "the scene has nothing to draw")
    yfov = np.radians(cam.yfov_deg)
    pose, yfov, znear, zfar = frame_bounds(
        *bounds, yfov, aspect, cam.azimuth_deg, cam.elevation_deg, cam.margin
    )
    given = cam.model_fields_set  # settings reach the workers unset-aware (exclude_unset)
    if "znear" in given:
        znear = cam.znear
    if "zfar" in given:
        zfar = cam.zfar
    if cam.projection == "orthographic":
        radius = max(float(np.linalg.norm(bounds[1] - bounds[0])) / 2.0, 1e-6)
        ymag = cam.ymag or framing_ymag(radius, cam.margin, aspect)
        proj = orthographic_matrix(ymag * aspect, ymag, znear, zfar)
        return _view_camera(pose, proj, "orthographic", znear, zfar)
    return _view_camera(
        pose, perspective_matrix(yfov, aspect, znear, zfar), "perspective", znear, zfar
    )


def _scene_camera(camera: Camera, pose: np.ndarray, settings: RenderSettings) -> ViewCamera:
    width, height = settings.width, settings.height
    aspect = width / height
    cam = settings.camera
    overrides = cam.model_fields_set if cam is not None else set()
    znear = cam.znear if "znear" in overrides else camera.znear
    zfar_value = camera.zfar if camera.zfar is not None else np.inf
    zfar = cam.zfar if "zfar" in overrides else zfar_value
    if cam is not None and cam.fx is not None:
        proj = intrinsics_matrix(cam.fx, cam.fy, cam.cx, cam.cy, width, height, znear, zfar)
        return _view_camera(pose, proj, "perspective", znear, zfar)
    if camera.projection == "orthographic":
        if not np.isfinite(zfar):
            zfar = znear + 1000.0
        proj = orthographic_matrix(camera.ymag * aspect, camera.ymag, znear, zfar)
        return _view_camera(pose, proj, "orthographic", znear, zfar)
    if camera.projection == "intrinsics":
        proj = intrinsics_matrix(
            camera.fx, camera.fy, camera.cx, camera.cy, width, height, znear, zfar
        )
        return _view_camera(pose, proj, "perspective", znear, zfar)
    return _view_camera(
        pose, perspective_matrix(camera.yfov, aspect, znear, zfar), "perspective", znear, zfar
    )


def _orthonormal_pose(pose: np.ndarray) -> np.ndarray:
    """Removes scale from a camera node's world matrix (glTF cameras ignore node scale)."""
    out = np.eye(4)
    rot = pose[:3, :3]
    u, _, vt = np.linalg.svd(rot)
    r = u @ vt
    if np.linalg.det(r) < 0:
        r = -r
    out[:3, :3], out[:3, 3] = r, pose[:3, 3]
    return out


def _view_camera(
    pose: np.ndarray, proj: np.ndarray, kind: str, znear: float, zfar: float
) -> ViewCamera:
    forward = -pose[:3, 2] / np.linalg.norm(pose[:3, 2])
    return ViewCamera(
        view=np.linalg.inv(pose),
        projection=proj,
        kind=kind,  # type: ignore[arg-type]
        znear=float(znear),
        zfar=float(zfar),
        eye=pose[:3, 3].copy(),
        forward=forward,
    )
