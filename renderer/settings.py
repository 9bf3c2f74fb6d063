"""Render settings (README "Settings"), shared by the CLI, the library and the web API.

Pydantic v2 models with explicit defaults. Schema errors (a non-square ``samples``, an unknown
``shading``) are validation errors (422); values over a configured limit are checked separately
by :func:`check_limits` (413), before any work starts.
"""

from __future__ import annotations

import base64
import copy
import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from renderer.errors import LimitError

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[float], Field(min_length=4, max_length=4)]

# Every list of allowed values is defined once, as a Literal here; the tuples are derived from it
# (get_args) for the code, the service and the error messages.
OutputName = Literal["color.png", "image.exr", "depth.exr", "depth.png", "label.png", "normal.exr"]
OUTPUT_NAMES: tuple[str, ...] = get_args(OutputName)
OutputFormat = Literal["png", "exr", "depth_png", "depth_exr"]
OUTPUT_FORMATS: tuple[str, ...] = get_args(OutputFormat)
CameraProjection = Literal["perspective", "orthographic"]


AUTO_AZIMUTH_DEG = 45.0
"""Automatic framing's default direction: a 3/4 view (a camera object that asks for it)."""
AUTO_ELEVATION_DEG = 30.0
AUTO_MARGIN = 0.05
AUTO_FIELDS = {
    "azimuth_deg": AUTO_AZIMUTH_DEG,
    "elevation_deg": AUTO_ELEVATION_DEG,
    "margin": AUTO_MARGIN,
}


class CameraSettings(BaseModel):
    """A camera given by the request, replacing the scene's.

    Either a look-at camera (``eye``, ``target``, ``up``) with a perspective ``yfov_deg``,
    an orthographic ``ymag`` (half height) or pinhole intrinsics ``fx, fy, cx, cy`` in pixels;
    or ``gltf_camera``: the index of one of the scene's cameras; or automatic framing
    (``auto``, or neither ``eye`` nor ``gltf_camera``): the camera looks at the centre of the
    scene's bounds from the direction ``azimuth_deg`` (about +Y, 0 = from +Z, 90 = from +X)
    and ``elevation_deg`` (above the horizon), far enough that the bounding sphere, grown by
    ``margin`` (a fraction of its radius), fills the frame's smaller field of view.
    """

    model_config = ConfigDict(extra="forbid")

    eye: Vec3 | None = None
    target: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    up: Vec3 = Field(default_factory=lambda: [0.0, 1.0, 0.0])
    projection: CameraProjection = "perspective"
    yfov_deg: float = Field(45.0, gt=0.0, lt=180.0)
    ymag: float | None = Field(None, gt=0.0)
    znear: float = Field(0.01, gt=0.0)
    zfar: float = Field(1000.0, gt=0.0)
    fx: float | None = Field(None, gt=0.0)
    fy: float | None = Field(None, gt=0.0)
    cx: float | None = None
    cy: float | None = None
    gltf_camera: int | None = Field(None, ge=0)
    auto: bool | None = Field(
        None,
        description="frame the scene's bounds automatically (also when neither eye nor"
        " gltf_camera is given), even when the scene has cameras",
    )
    azimuth_deg: float = Field(
        AUTO_AZIMUTH_DEG, description="auto: direction about +Y, 0 = from +Z, 90 = from +X"
    )
    elevation_deg: float = Field(
        AUTO_ELEVATION_DEG, ge=-90.0, le=90.0, description="auto: degrees above the horizon"
    )
    margin: float = Field(
        AUTO_MARGIN, ge=0.0, le=10.0, description="auto: room around the bounding sphere"
    )

    @property
    def is_auto(self) -> bool:
        """Automatic framing: ``auto`` true, or neither ``eye`` nor ``gltf_camera``."""
        return bool(self.auto) or (
            self.auto is None and self.eye is None and self.gltf_camera is None
        )

    @model_validator(mode="after")
    def _consistent(self) -> CameraSettings:
        if self.auto is False and self.gltf_camera is None and self.eye is None:
            raise ValueError(
                "either 'eye' (with 'target'), 'gltf_camera' or auto framing is required"
            )
        if self.auto and (self.eye is not None or self.gltf_camera is not None):
            raise ValueError("auto framing picks the eye itself: give no 'eye' or 'gltf_camera'")
        # compared with the defaults, not by the fields set: a framing field given at its
        # default value changes nothing, so it is no contradiction
        framing = [name for name in AUTO_FIELDS if getattr(self, name) != AUTO_FIELDS[name]]
        if framing and not self.is_auto:
            raise ValueError(f"{framing[0]!r} applies only to auto framing")
        if self.is_auto and self.target != [0.0, 0.0, 0.0]:
            raise ValueError("auto framing looks at the centre of the scene: give no 'target'")
        if self.zfar <= self.znear:
            raise ValueError("zfar must be greater than znear")
        intrinsics = [self.fx, self.fy, self.cx, self.cy]
        if any(v is not None for v in intrinsics) and any(v is None for v in intrinsics):
            raise ValueError("pinhole intrinsics need all of fx, fy, cx, cy")
        for name in ("eye", "target", "up"):
            value = getattr(self, name)
            if value is not None and not all(math.isfinite(v) for v in value):
                raise ValueError(f"'{name}' must be finite")
        return self


BuiltInEnvironment = Literal["neutral"]
BUILT_IN_ENVIRONMENTS: tuple[str, ...] = get_args(BuiltInEnvironment)
"""The environments built in (renderer/shading/environment.py ``BUILT_IN``), by name."""
EnvironmentChoice = Literal[BuiltInEnvironment, "none"]
ENVIRONMENT_CHOICES: tuple[str, ...] = get_args(EnvironmentChoice)


class EnvironmentSettings(BaseModel):
    """An environment: an equirectangular image (base64 PNG, JPEG, EXR or Radiance HDR) or a
    built-in one by ``name``, its radiance scaled by ``intensity`` and turned about +Y."""

    model_config = ConfigDict(extra="forbid")

    image: str | None = Field(None, min_length=1, description="base64 equirectangular image")
    name: BuiltInEnvironment | None = Field(
        None, description="a built-in environment instead of an image"
    )
    intensity: float = Field(1.0, ge=0.0)
    rotation_deg: float = 0.0

    @model_validator(mode="after")
    def _one_source(self) -> EnvironmentSettings:
        if (self.image is None) == (self.name is None):
            raise ValueError("give either 'image' or 'name' (a built-in environment)")
        if not (math.isfinite(self.intensity) and math.isfinite(self.rotation_deg)):
            raise ValueError("intensity and rotation_deg must be finite")
        return self


class WireframeSettings(BaseModel):
    """How ``shading: "wireframe"`` draws the edges."""

    model_config = ConfigDict(extra="forbid")

    line_width: float = Field(
        1.0, gt=0.0, le=64.0, description="in output pixels, whatever samples is"
    )
    line_color: Vec4 | None = Field(
        None, description="linear RGBA; null: each triangle's base colour"
    )
    hidden_line_removal: bool = Field(
        True, description="false: every edge, also those behind surfaces"
    )


class ToonSettings(BaseModel):
    """How ``shading: "toon"`` quantizes the light: N·L through a 1-D ramp."""

    model_config = ConfigDict(extra="forbid")

    bands: int = Field(
        3, ge=1, le=256, description="tones of the built-in ramp: band k = (k + 0.5) / bands"
    )
    ramp: str | None = Field(
        None,
        min_length=1,
        description="base64 PNG/JPEG: a 1-D ramp (its middle row, dark to light, sRGB), in"
        " place of the built-in one; its width is the number of bands",
    )
    specular: bool = Field(
        False, description="add K_S where the specular sum reaches 0.5 (a hard highlight)"
    )


class HatchingSettings(BaseModel):
    """How ``shading: "hatching"`` draws: tonal art maps chosen by the light's intensity."""

    model_config = ConfigDict(extra="forbid")

    tones: list[Annotated[str, Field(min_length=1)]] | None = Field(
        None,
        min_length=2,
        max_length=16,
        description="base64 PNG/JPEG tonal art map, lightest first (null: the built-in six"
        " procedural tones)",
    )
    scale: float = Field(4.0, gt=0.0, le=1e4, description="repeats of the map per uv unit")


class OutlineSettings(BaseModel):
    """Outlines drawn from the depth and normal buffers after shading, in output pixels."""

    model_config = ConfigDict(extra="forbid")

    silhouette: bool = Field(True, description="where the surface ends or jumps in depth")
    crease_deg: float | None = Field(
        60.0,
        gt=0.0,
        le=180.0,
        description="where neighbouring normals differ by more than this angle; null: none",
    )
    depth_ratio: float = Field(
        0.05, gt=0.0, description="a depth jump over this fraction of the nearer depth"
    )
    width_px: float = Field(1.0, ge=1.0, le=64.0, description="in output pixels")
    color: Vec4 = Field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0], description="linear RGBA")


class ProjectorSettings(BaseModel):
    """A photograph projected onto the scene from a camera pose (projective texture mapping)."""

    model_config = ConfigDict(extra="forbid")

    image: str = Field(
        ..., min_length=1, description="base64 PNG/JPEG: the photo (its size is the projector's)"
    )
    camera: CameraSettings = Field(
        ...,
        description="the pose and lens, as the main camera's look-at form: eye, target, up and"
        " yfov_deg, ymag (orthographic) or fx, fy, cx, cy in the photo's pixels",
    )

    @model_validator(mode="after")
    def _look_at(self) -> ProjectorSettings:
        if self.camera.eye is None or self.camera.gltf_camera is not None or self.camera.auto:
            raise ValueError("a projector's camera is a look-at camera: give 'eye' (and 'target')")
        return self


TurntableAxis = Literal["x", "y", "z"]
TURNTABLE_AXES: tuple[str, ...] = get_args(TurntableAxis)


class TurntableSettings(BaseModel):
    """A batch of ``frames`` renders whose camera orbits the scene (renderer/batch.py,
    README "Batches"): frame k looks from azimuth 360·k/frames degrees about ``axis`` and
    ``elevation_deg`` above the plane perpendicular to it."""

    model_config = ConfigDict(extra="forbid")

    frames: int = Field(..., ge=1, description="renders in the orbit")
    axis: TurntableAxis = Field("y", description="the world axis the camera orbits about")
    elevation_deg: float = Field(
        AUTO_ELEVATION_DEG, gt=-90.0, lt=90.0, description="degrees above the orbit's plane"
    )


class AnimationSettings(BaseModel):
    """Which glTF animation to sample, and when, before drawing (skins and morph targets follow)."""

    model_config = ConfigDict(extra="forbid")

    index: int | None = Field(None, ge=0, description="animation index (default 0 unless name)")
    name: str | None = Field(None, min_length=1, description="animation name, instead of index")
    time_s: float = Field(
        0.0, description="seconds; clamped to the animation's first and last keys"
    )

    @model_validator(mode="after")
    def _one_choice(self) -> AnimationSettings:
        if self.index is not None and self.name is not None:
            raise ValueError("give 'index' or 'name', not both")
        if not math.isfinite(self.time_s):
            raise ValueError("time_s must be finite")
        return self


Shading = Literal["phong", "gouraud", "flat", "wireframe", "unlit", "normals", "toon", "hatching"]
SHADINGS: tuple[str, ...] = get_args(Shading)
TextureFilter = Literal["trilinear", "nearest", "bilinear", "summed_area", "anisotropic"]
TEXTURE_FILTERS: tuple[str, ...] = get_args(TextureFilter)
Reflectance = Literal["auto", "phong", "blinn_phong", "pbr"]
REFLECTANCES: tuple[str, ...] = get_args(Reflectance)
ToneMapping = Literal["auto", "none", "khr_pbr_neutral", "aces"]
TONE_MAPPINGS: tuple[str, ...] = get_args(ToneMapping)
Visibility = Literal["zbuffer", "painter", "newell", "warnock", "watkins", "bsp"]
VISIBILITIES: tuple[str, ...] = get_args(Visibility)
Rasterizer = Literal["edge_function", "sweep_line"]
RASTERIZERS: tuple[str, ...] = get_args(Rasterizer)
Interpolation = Literal["perspective", "affine"]
ColorSpace = Literal["srgb", "linear"]


class RenderSettings(BaseModel):
    """Everything that says how to render a scene. Every field is optional."""

    model_config = ConfigDict(extra="forbid")

    width: int = Field(512, gt=0, description="image width in pixels")
    height: int = Field(512, gt=0, description="image height in pixels")
    camera: CameraSettings | None = None
    scene: int | None = Field(None, ge=0, description="glTF scene index (default: the file's)")
    animation: AnimationSettings | None = Field(
        None, description="sample a glTF animation before drawing (default: the rest pose)"
    )
    material_variant: str | None = Field(
        None,
        min_length=1,
        description="a KHR_materials_variants variant by name: its materials replace the"
        " primitives' own where it maps them (default: the file's materials)",
    )
    shading: Shading = "phong"
    reflectance: Reflectance = Field(
        "auto",
        description="auto: the glTF metallic-roughness BRDF (pbr) for glTF materials, Phong for"
        " native materials and materials with explicit Phong terms; phong (V·R), blinn_phong"
        " (N·H) or pbr for every material",
    )
    exposure: float = Field(
        0.0,
        ge=-64.0,
        le=64.0,
        description="EV stops: 8-bit colour × 2^exposure before tone mapping",
    )
    tone_mapping: ToneMapping = Field(
        "auto",
        description="8-bit colour only (EXR stays scene-linear): auto = khr_pbr_neutral when a"
        " PBR material is drawn, else none; aces = Narkowicz's fit",
    )
    visibility: Visibility = Field(
        "zbuffer",
        description="hidden-surface algorithm: z-buffer, painter's depth sort, Newell-Newell-"
        "Sancha (split on cycles), Warnock (area subdivision), Watkins (scan line), BSP tree",
    )
    rasterizer: Rasterizer = Field(
        "edge_function",
        description="scan conversion of the zbuffer and painter modes: edge functions over "
        "tiles, or a sweep line with an active edge table (the same pixels)",
    )
    interpolation: Interpolation = "perspective"
    texture_filter: TextureFilter = "trilinear"
    samples: int = Field(1, ge=1, description="supersamples per pixel: a square number")
    cull_backfaces: bool = False
    line_width: float = Field(
        1.0,
        gt=0.0,
        le=64.0,
        description="width of glTF line primitives (LINES, LINE_STRIP, LINE_LOOP) in output pixels",
    )
    point_size: float = Field(
        1.0, gt=0.0, le=64.0, description="side of glTF POINTS squares in output pixels"
    )
    shadows: bool = False
    shadow_map_size: int = Field(
        1024,
        ge=16,
        description="texels along a shadow map's side (with shadows; at most the configured"
        " max_shadow_map_size)",
    )
    shadow_bias: float = Field(
        1.5,
        ge=0.0,
        le=64.0,
        description="shadow-map texels a point moves along its normal before the lookup"
        " (against acne; larger detaches shadows from their casters)",
    )
    ambient: Vec3 = Field(default_factory=lambda: [0.1, 0.1, 0.1])
    headlight: bool | None = Field(
        None,
        description="a white directional light along the view for a scene without lights;"
        " null (default): on, except where image-based light lights the frame's PBR materials"
        " (as glTF viewers light a file without lights by its environment alone)",
    )
    environment: EnvironmentSettings | EnvironmentChoice | None = Field(
        None,
        description="light and reflections from around the scene: an image or a built-in"
        " environment ({image|name, intensity, rotation_deg}, or a name alone); 'none': no"
        " environment; unset: 'neutral' lights PBR materials (and is the 'environment'"
        " background), Phong materials get no environment reflection",
    )
    wireframe: WireframeSettings = Field(default_factory=WireframeSettings)
    toon: ToonSettings = Field(default_factory=ToonSettings)
    hatching: HatchingSettings = Field(default_factory=HatchingSettings)
    projectors: list[ProjectorSettings] = Field(
        default_factory=list,
        max_length=8,
        description="photos projected onto the surfaces they see (the last to see a point wins)",
    )
    outlines: OutlineSettings | None = Field(
        None, description="outlines over any shading mode; null: none"
    )
    background: Vec4 | Literal["environment"] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    format: OutputFormat = "png"
    outputs: list[OutputName] = Field(
        default_factory=lambda: ["color.png", "depth.exr"], min_length=1
    )
    color_space: ColorSpace = "srgb"
    depth_scale: float = Field(
        0.001,
        gt=0.0,
        description="metres (scene units) per count of depth.png (default millimetres: up to"
        " 65.535 m; farther depths saturate at 65535 with a warning, 0 is no surface)",
    )
    frames: list[dict[str, Any]] | None = Field(
        None,
        min_length=1,
        description="a batch (jobs and the CLI): one render per entry, each a partial"
        " RenderSettings deep-merged over these settings (not frames, turntable or outputs)",
    )
    turntable: TurntableSettings | None = Field(
        None, description="a batch (jobs and the CLI): the camera orbits the scene"
    )

    @field_validator("samples")
    @classmethod
    def _square(cls, v: int) -> int:
        root = math.isqrt(v)
        if root * root != v:
            raise ValueError("samples must be a square number (1, 4, 9, 16, ...)")
        return v

    @field_validator("environment", mode="before")
    @classmethod
    def _environment_name(cls, v: Any) -> Any:
        """A built-in environment's name alone means ``{"name": name}`` (one shape after)."""
        return {"name": v} if isinstance(v, str) and v in BUILT_IN_ENVIRONMENTS else v

    @model_validator(mode="after")
    def _background(self) -> RenderSettings:
        if self.background == "environment" and self.environment == "none":
            raise ValueError("background 'environment' needs an environment (not 'none')")
        if not isinstance(self.background, str) and not all(
            math.isfinite(v) for v in self.background
        ):
            raise ValueError("background must be finite")
        if not all(math.isfinite(v) for v in self.ambient):
            raise ValueError("ambient must be finite")
        if self.frames is not None and self.turntable is not None:
            raise ValueError("give either 'frames' or 'turntable', not both")
        return self

    @property
    def is_batch(self) -> bool:
        """Several frames (``frames`` or ``turntable``): a job or the CLI, never one render."""
        return self.frames is not None or self.turntable is not None

    @property
    def samples_per_axis(self) -> int:
        return math.isqrt(self.samples)


def inline_image_assets(raw: Any, assets: dict[str, bytes]) -> Any:
    """Raw settings with every image field that names an uploaded file replaced by its base64.

    The image fields (``environment.image``, ``toon.ramp``, ``hatching.tones[i]``,
    ``projectors[i].image``) take base64; a multipart request may instead upload the image as
    an ``assets`` part and give its file name. Anything else is left as it is (and validated
    as usual).
    """
    if not isinstance(raw, dict) or not assets:
        return raw
    out = copy.deepcopy(raw)

    def inline(holder: dict | list, key: str | int) -> None:
        value = holder[key]
        if isinstance(value, str) and value in assets:
            holder[key] = base64.b64encode(assets[value]).decode("ascii")

    for block, key in (("environment", "image"), ("toon", "ramp")):
        if isinstance(out.get(block), dict) and key in out[block]:
            inline(out[block], key)
    tones = out.get("hatching", {}).get("tones") if isinstance(out.get("hatching"), dict) else None
    if isinstance(tones, list):
        for i in range(len(tones)):
            inline(tones, i)
    if isinstance(out.get("projectors"), list):
        for projector in out["projectors"]:
            if isinstance(projector, dict) and "image" in projector:
                inline(projector, "image")
    return out


def merge_settings(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Partial settings ``override`` over ``base`` (both JSON objects): objects merge field by
    field (``{"wireframe": {"line_width": 3}}`` keeps the base's line colour, ``{"camera":
    {"eye": [4, 0, 0]}}`` its target), anything else replaces. A compare's variants and a
    batch's frames are merged by it."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_settings(out[key], value)
        else:
            out[key] = value
    return out


@dataclass(frozen=True)
class Limits:
    """Configured limits, checked before work starts (a value over one is a 413)."""

    max_width: int = 8192
    max_height: int = 8192
    max_pixels: int = 4096 * 4096
    max_samples: int = 16
    max_triangles: int = 2_000_000
    max_texture_pixels: int = 4096 * 4096
    max_supersampled_pixels: int = 64 * 1024 * 1024
    max_frames: int = 1000
    max_batch_pixels: int = 1024 * 1024 * 1024
    max_compare_variants: int = 12
    max_compare_pixels: int = 4096 * 4096
    max_visibility_fragments: int = 4_000_000
    """Triangles and split pieces the newell and bsp visibility modes may make (else 413)."""
    max_shadow_map_size: int = 4096
    """Texels along a shadow map's side (``shadow_map_size``)."""


def check_limits(settings: RenderSettings, limits: Limits, triangles: int | None = None) -> None:
    """Raises :class:`LimitError` naming the first setting over its limit."""
    if settings.width > limits.max_width:
        raise LimitError(["settings", "width"], f"width {settings.width} > {limits.max_width}")
    if settings.height > limits.max_height:
        raise LimitError(["settings", "height"], f"height {settings.height} > {limits.max_height}")
    pixels = settings.width * settings.height
    if pixels > limits.max_pixels:
        raise LimitError(["settings", "width"], f"{pixels} pixels > {limits.max_pixels}")
    if settings.samples > limits.max_samples:
        raise LimitError(
            ["settings", "samples"], f"samples {settings.samples} > {limits.max_samples}"
        )
    if pixels * settings.samples > limits.max_supersampled_pixels:
        raise LimitError(
            ["settings", "samples"],
            f"{pixels * settings.samples} samples in all > {limits.max_supersampled_pixels}",
        )
    if settings.shadows and settings.shadow_map_size > limits.max_shadow_map_size:
        raise LimitError(
            ["settings", "shadow_map_size"],
            f"shadow_map_size {settings.shadow_map_size} > {limits.max_shadow_map_size}",
        )
    if triangles is not None and triangles > limits.max_triangles:
        raise LimitError(["scene"], f"{triangles} triangles > {limits.max_triangles}")
