"""glTF materials → :class:`renderer.scene.model.Material` (README's Phong mapping), with textures,
samplers, KHR_texture_transform, KHR_materials_unlit / emissive_strength and ``extras``.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Callable, Mapping

import numpy as np
from PIL import Image, UnidentifiedImageError

from renderer.errors import LimitError, SceneError
from renderer.scene.gltf._json import (
    as_numbers,
    child,
    get_bool,
    get_enum,
    get_index,
    get_int,
    get_number,
    get_numbers,
    get_object,
    get_objects,
    get_str,
)
from renderer.scene.gltf.accessors import AccessorReader
from renderer.scene.gltf.container import resolve_uri
from renderer.scene.gltf.khr_materials import apply_clearcoat_and_sheen, apply_transmission
from renderer.scene.model import ALPHA_MODES as OUR_ALPHA_MODES
from renderer.scene.model import (
    COLOR_SLOTS,
    SOLID_TEXTURES,
    Material,
    Sampler,
    SolidTexture,
    TextureImage,
    TextureRef,
    TextureTransform,
)
from renderer.scene.model import WRAP_MODES as OUR_WRAP_MODES
from renderer.shading.phong import PHONG_COLOURS, PHONG_TERMS
from renderer.textures.images import decode_ktx2_rgba8, sniff_format
from renderer.textures.sampling import GL_FILTER_NAMES

WRAP_MODES = {10497: "repeat", 33071: "clamp_to_edge", 33648: "mirrored_repeat"}
MIN_FILTERS = GL_FILTER_NAMES
MAG_FILTERS = {k: v for k, v in GL_FILTER_NAMES.items() if k in (9728, 9729)}
ALPHA_MODES = {"OPAQUE": "opaque", "MASK": "mask", "BLEND": "blend"}
assert set(WRAP_MODES.values()) == set(OUR_WRAP_MODES)
assert set(ALPHA_MODES.values()) == set(OUR_ALPHA_MODES)
GLTF_IMAGE_MIMES = {
    "png": "image/png",
    "jpeg": "image/jpeg",
    "webp": "image/webp",
    "ktx2": "image/ktx2",
}
"""The sniffed formats a glTF image may have (glTF 2.0 core PNG and JPEG, EXT_texture_webp,
KHR_texture_basisu)."""
IMAGE_EXTENSIONS = ("KHR_texture_basisu", "EXT_texture_webp")
"""Texture extensions whose ``source`` replaces the core one (we read both formats, so the
spec's rule applies: a client that supports the extension uses its image, the core ``source``
being the fallback for those that do not)."""


class MaterialBuilder:
    """Builds materials, sharing one :class:`TextureImage` per glTF image (decoding caches)."""

    def __init__(
        self,
        document: dict,
        accessors: AccessorReader,
        assets: Mapping[str, bytes],
        max_texture_pixels: int,
        warnings_out: list[str],
    ):
        self.document = document
        self.accessors = accessors
        self.assets = assets
        self.max_texture_pixels = max_texture_pixels
        self.warnings = warnings_out
        self.textures = get_objects(document, "textures", "")
        self.images = get_objects(document, "images", "")
        self.samplers = get_objects(document, "samplers", "")
        self._images: dict[int, TextureImage] = {}
        self._samplers: dict[int, Sampler] = {}

    def build_all(self, poll: Callable[[], None] | None = None) -> list[Material]:
        """Every material of the file (``poll`` called before each: it may raise)."""
        out = []
        for i, m in enumerate(get_objects(self.document, "materials", "")):
            if poll is not None:
                poll()
            out.append(self.material(i, m))
        return out

    def material(self, index: int, obj: dict) -> Material:
        """Material ``index`` of the file."""
        loc = f"/materials/{index}"
        pbr = get_object(obj, "pbrMetallicRoughness", loc) or {}
        ploc = child(loc, "pbrMetallicRoughness")
        extensions = get_object(obj, "extensions", loc) or {}
        eloc = child(loc, "extensions")
        strength = 1.0
        emissive_ext = get_object(extensions, "KHR_materials_emissive_strength", eloc)
        if emissive_ext is not None:
            strength = get_number(
                emissive_ext,
                "emissiveStrength",
                child(eloc, "KHR_materials_emissive_strength"),
                1.0,
                minimum=0.0,
            )
        emissive = get_numbers(obj, "emissiveFactor", loc, 3, [0.0, 0.0, 0.0], minimum=0.0)
        material = Material(
            name=get_str(obj, "name", loc, ""),
            base_color=np.array(
                get_numbers(pbr, "baseColorFactor", ploc, 4, [1.0] * 4, minimum=0.0, maximum=1.0),
                np.float32,
            ),
            metallic=get_number(pbr, "metallicFactor", ploc, 1.0, minimum=0.0, maximum=1.0),
            roughness=get_number(pbr, "roughnessFactor", ploc, 1.0, minimum=0.0, maximum=1.0),
            emissive=np.array(emissive, np.float32) * np.float32(strength),
            alpha_mode=get_enum(obj, "alphaMode", loc, ALPHA_MODES, "opaque"),
            alpha_cutoff=get_number(obj, "alphaCutoff", loc, 0.5, minimum=0.0),
            double_sided=get_bool(obj, "doubleSided", loc, False),
            unlit=get_object(extensions, "KHR_materials_unlit", eloc) is not None,
            metallic_roughness=True,
        )
        slots = self._pbr_extensions(material, extensions, eloc)
        slots += [
            ("base_color", pbr, ploc, "baseColorTexture", None),
            ("metallic_roughness", pbr, ploc, "metallicRoughnessTexture", None),
            ("normal", obj, loc, "normalTexture", "scale"),
            ("occlusion", obj, loc, "occlusionTexture", "strength"),
            ("emissive", obj, loc, "emissiveTexture", None),
        ]
        for slot, parent, parent_loc, key, scale_key in slots:
            info = get_object(parent, key, parent_loc)
            if info is None:
                continue
            ref = self.texture_ref(info, child(parent_loc, key), slot in COLOR_SLOTS, scale_key)
            if ref is not None:
                material.textures[slot] = ref
        apply_transmission(material, extensions, eloc, self.texture_ref)
        apply_clearcoat_and_sheen(material, extensions, eloc, self.texture_ref)
        extras = obj.get("extras")
        if isinstance(extras, dict):
            xloc = child(loc, "extras")
            phong = get_object(extras, "phong", xloc)
            if phong is not None:
                material.phong = parse_phong(phong, child(xloc, "phong"))
            solid = get_object(extras, "solid_texture", xloc)
            if solid is not None:
                material.solid_texture = parse_solid_texture(solid, child(xloc, "solid_texture"))
        return material

    def _pbr_extensions(
        self, material: Material, extensions: dict, eloc: str
    ) -> list[tuple[str, dict, str, str, None]]:
        """KHR_materials_ior and KHR_materials_specular into ``material``; the texture slots
        the latter names (to be read with the core ones)."""
        ior_ext = get_object(extensions, "KHR_materials_ior", eloc)
        if ior_ext is not None:
            iloc = child(eloc, "KHR_materials_ior")
            ior = get_number(ior_ext, "ior", iloc, 1.5, minimum=0.0)
            if 0.0 < ior < 1.0:
                raise SceneError(iloc + "/ior", f"ior {ior} must be 0 or at least 1")
            material.ior = ior
        spec = get_object(extensions, "KHR_materials_specular", eloc)
        if spec is None:
            return []
        sloc = child(eloc, "KHR_materials_specular")
        material.specular = get_number(spec, "specularFactor", sloc, 1.0, minimum=0.0, maximum=1.0)
        material.specular_color = np.array(
            get_numbers(spec, "specularColorFactor", sloc, 3, [1.0] * 3, minimum=0.0), np.float32
        )
        return [
            ("specular", spec, sloc, "specularTexture", None),
            ("specular_color", spec, sloc, "specularColorTexture", None),
        ]

    def texture_ref(
        self, info: dict, loc: str, srgb: bool, scale_key: str | None
    ) -> TextureRef | None:
        """A textureInfo object → TextureRef (None, with a warning, for a texture with no image
        we can read)."""
        texture_index = get_index(info, "index", loc, len(self.textures), "textures", required=True)
        texcoord = get_int(info, "texCoord", loc, 0, minimum=0)
        scale = get_number(info, scale_key, loc, 1.0) if scale_key else 1.0
        if scale_key == "strength":
            scale = min(max(scale, 0.0), 1.0)
        tloc = f"/textures/{texture_index}"
        texture = self.textures[texture_index]
        source = get_index(texture, "source", tloc, len(self.images), "images")
        texture_ext = get_object(texture, "extensions", tloc) or {}
        for name in IMAGE_EXTENSIONS:
            ext = get_object(texture_ext, name, child(tloc, "extensions"))
            if ext is not None:
                source = get_index(
                    ext,
                    "source",
                    child(child(tloc, "extensions"), name),
                    len(self.images),
                    "images",
                    required=True,
                )
                break
        if source is None:
            self.warnings.append(f"{tloc}: texture has no image we can read; ignored")
            return None
        sampler_index = get_index(texture, "sampler", tloc, len(self.samplers), "samplers")
        transform = None
        info_ext = get_object(info, "extensions", loc) or {}
        khr = get_object(info_ext, "KHR_texture_transform", child(loc, "extensions"))
        if khr is not None:
            transform = parse_texture_transform(
                khr, child(child(loc, "extensions"), "KHR_texture_transform")
            )
            if transform.texcoord is not None:
                texcoord = transform.texcoord
        return TextureRef(
            image=self.image(source),
            sampler=self.sampler(sampler_index),
            texcoord=texcoord,
            scale=scale,
            transform=transform,
            srgb=srgb,
        )

    def sampler(self, index: int | None) -> Sampler:
        """Sampler ``index`` (None: glTF's default, repeat with the renderer's filter)."""
        if index is None:
            return Sampler()
        if index not in self._samplers:
            loc = f"/samplers/{index}"
            obj = self.samplers[index]
            self._samplers[index] = Sampler(
                wrap_s=get_enum(obj, "wrapS", loc, WRAP_MODES, "repeat"),
                wrap_t=get_enum(obj, "wrapT", loc, WRAP_MODES, "repeat"),
                mag_filter=get_enum(obj, "magFilter", loc, MAG_FILTERS, None),
                min_filter=get_enum(obj, "minFilter", loc, MIN_FILTERS, None),
            )
        return self._samplers[index]

    def image(self, index: int) -> TextureImage:
        """Image ``index``'s bytes, checked to be a decodable PNG/JPEG/WebP/KTX2 within the
        limits."""
        if index in self._images:
            return self._images[index]
        loc = f"/images/{index}"
        obj = self.images[index]
        declared = get_str(obj, "mimeType", loc, None)
        if "uri" in obj:
            data, uri_type = resolve_uri(get_str(obj, "uri", loc), child(loc, "uri"), self.assets)
            declared = declared or uri_type
        elif "bufferView" in obj:
            view = get_index(
                obj, "bufferView", loc, len(self.accessors.buffer_views), "bufferViews"
            )
            data = self.accessors.view_data(view)
        else:
            raise SceneError(loc, "an image needs a uri or a bufferView")
        mime = check_image(data, loc, self.max_texture_pixels)
        image = TextureImage(data=data, name=loc, mime=mime)
        self._images[index] = image
        return image


def check_image(data: bytes, loc: str, max_pixels: int) -> str:
    """Sniffs and verifies encoded image bytes; returns their MIME type.

    Raises:
        SceneError: not a PNG/JPEG/WebP/KTX2, or Pillow cannot read its header / verify it,
            or the KTX2 transcoder rejects it.
        LimitError: more than ``max_pixels`` pixels, or over Pillow's decompression-bomb size.
    """
    mime = GLTF_IMAGE_MIMES.get(sniff_format(data))
    if mime is None:
        raise SceneError(loc, f"not a PNG, JPEG, WebP or KTX2 image (starts with {data[:8]!r})")
    if mime == "image/ktx2":
        # transcoded here (size checked first) so a corrupt payload is refused when the file
        # loads, as a corrupt Draco stream is (≈ 15 ms for a 1024² texture, BENCHMARKS.md)
        decode_ktx2_rgba8(data, name=loc, max_pixels=max_pixels)
        return mime
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as img:
                width, height = img.size
                if width * height > max_pixels:
                    raise LimitError(
                        loc, f"{width}×{height} image is over the limit of {max_pixels} pixels"
                    )
                img.verify()
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise LimitError(  # Pillow's own threshold is not the configured limit: quote ours
            loc, f"the image is over the limit of {max_pixels} pixels (a decompression bomb)"
        ) from None
    except LimitError:
        raise
    except UnidentifiedImageError:
        raise SceneError(loc, f"unreadable {mime} image: its header is corrupt") from None
    except Exception as exc:  # Pillow raises many types for corrupt data
        raise SceneError(loc, f"unreadable {mime} image: {exc}") from None
    return mime


def parse_texture_transform(obj: dict, loc: str) -> TextureTransform:
    """A KHR_texture_transform object."""
    offset = get_numbers(obj, "offset", loc, 2, [0.0, 0.0])
    scale = get_numbers(obj, "scale", loc, 2, [1.0, 1.0])
    return TextureTransform(
        offset=(offset[0], offset[1]),
        rotation=get_number(obj, "rotation", loc, 0.0),
        scale=(scale[0], scale[1]),
        texcoord=get_int(obj, "texCoord", loc, None, minimum=0),
    )


def parse_phong(obj: dict, loc: str) -> dict[str, np.ndarray | float]:
    """``extras.phong``: ka, kd, ks, ke as 3 numbers (or one grey value), shininess ≥ 0."""
    out: dict[str, np.ndarray | float] = {}
    for key, value in obj.items():
        if key in PHONG_COLOURS:
            if isinstance(value, int | float) and not isinstance(value, bool):
                value = [value] * 3
            rgb = as_numbers(value, child(loc, key), 3, minimum=0.0)
            out[key] = np.array(rgb, np.float32)
        elif key == "shininess":
            out[key] = get_number(obj, key, loc, minimum=0.0)
        else:
            raise SceneError(child(loc, key), f"unknown Phong term ({', '.join(PHONG_TERMS)})")
    return out


def parse_solid_texture(obj: dict, loc: str) -> SolidTexture:
    """``extras.solid_texture``: type, scale, two colours."""
    kind = get_enum(obj, "type", loc, {k: k for k in SOLID_TEXTURES})
    scale = get_number(obj, "scale", loc, 1.0, exclusive_minimum=0.0)
    colors = obj.get("colors", [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    if not isinstance(colors, list) or len(colors) != 2:
        raise SceneError(child(loc, "colors"), "must be two [r, g, b] colours")
    pair = [as_numbers(c, child(child(loc, "colors"), i), 3) for i, c in enumerate(colors)]
    return SolidTexture(type=kind, scale=scale, colors=(tuple(pair[0]), tuple(pair[1])))
