"""The fused shading pass: a frame's tables packed once for
:func:`renderer.shading.fused_kernels.shade_kernel`, which shades a visibility buffer in one
kernel call (no per-pixel arrays between stages).

It serves the compiled kernels (``RENDER_KERNELS=numba``, the default) for the ``phong``,
``unlit`` and ``normals`` modes with every material texture slot of
:data:`~renderer.shading.fused_kernels.SLOTS`, any filter and wrap mode, texture transforms,
vertex colours, alpha masks and blending, shadow maps and the environment. Frames it does not
serve — the ``gouraud``, ``flat`` and ``wireframe`` modes, bump maps, solid textures — and the
numpy reference take the stage-by-stage path of :class:`renderer.shading.shader.Shader`.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer.kernels import kernel_input, resolve_kernels
from renderer.pipeline.rasterize import Visibility
from renderer.scene.model import TextureRef
from renderer.shading import fused_kernels as fk
from renderer.shading.ibl import ibl_kernel_args
from renderer.shading.layers import layered
from renderer.shading.lighting import pack_lights
from renderer.shading.texturing import gltf_transmissive
from renderer.textures import decode_texture, texcoord_of
from renderer.textures.sampling import (
    FILTERS,
    WRAP_MODES,
    _effective_filter,
    filter_for_sampler,
)
from renderer.textures.sampling_kernels import block_order_step
from renderer.textures.texture import Texture

if TYPE_CHECKING:
    from renderer.shading.shader import FrameShading, ShadedPixels

FUSED_MODES = {"phong": fk.PHONG, "unlit": fk.UNLIT, "normals": fk.NORMALS}
"""The shading modes the fused kernel runs, by their settings name."""


Memo = Callable[[Hashable, Callable[[], Any]], Any]
"""``memo(key, build)``: the value kept under ``key``, else ``build()`` kept under it."""


def _ro(a: np.ndarray, dtype: type) -> np.ndarray:
    return kernel_input(a, dtype)


@dataclass
class _Textures:
    """The distinct textures of a frame's references, packed one after another."""

    texels: np.ndarray
    texel_start: np.ndarray
    level_start: np.ndarray
    offsets: np.ndarray
    widths: np.ndarray
    heights: np.ndarray
    sat: np.ndarray
    sat_start: np.ndarray
    sat_size: np.ndarray

    @classmethod
    def pack(cls, textures: list[Texture], summed_area: list[bool]) -> _Textures:
        pyramids = [t.pyramid for t in textures]
        if len(pyramids) == 1:  # the common case: the texture's own arrays, no copy
            texels = pyramids[0].texels
        elif pyramids:
            texels = np.concatenate([p.texels.reshape(-1, 4) for p in pyramids])
        else:
            texels = np.zeros((1, 4), np.float32)
        sizes = [p.texels.reshape(-1, 4).shape[0] for p in pyramids]
        counts = [p.count for p in pyramids]
        sats = [
            t.sat.table.reshape(-1, 4) if wanted else np.zeros((1, 4))
            for t, wanted in zip(textures, summed_area, strict=True)
        ]
        sat_size = [
            (t.sat.width, t.sat.height) if wanted else (1, 1)
            for t, wanted in zip(textures, summed_area, strict=True)
        ]
        if len(sats) == 1:
            sat = sats[0]
        else:
            sat = np.concatenate(sats) if sats else np.zeros((1, 4))

        def starts(lengths: list[int]) -> np.ndarray:
            return np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64)

        def levels(name: str, dtype: type) -> np.ndarray:
            parts = [np.asarray(getattr(p, name), dtype) for p in pyramids]
            return np.concatenate(parts) if parts else np.zeros(1, dtype)

        return cls(
            texels=_ro(texels, np.float32),
            texel_start=_ro(starts(sizes), np.int64),
            level_start=_ro(starts(counts), np.int64),
            offsets=_ro(levels("offsets", np.int64), np.int64),
            widths=_ro(levels("widths", np.int32), np.int32),
            heights=_ro(levels("heights", np.int32), np.int32),
            sat=_ro(sat, np.float64),
            sat_start=_ro(starts([s.shape[0] for s in sats]), np.int64),
            sat_size=_ro(np.asarray(sat_size, np.int64).reshape(-1, 2), np.int64),
        )


@dataclass
class _SceneTables:
    """What the fused kernel reads of a frame's geometry, materials and textures: a function
    of the geometry, its material table, the mode, the texture filter setting, whether the
    rasterizer gives derivatives and the decoded textures (kept across frames by
    :meth:`FusedShading.for_frame`'s ``memo``)."""

    faces: np.ndarray
    face_item: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    mapped: np.ndarray
    item_ref: np.ndarray
    active: np.ndarray
    slot_col: np.ndarray
    refs: np.ndarray
    textures: _Textures
    uvs: np.ndarray
    tangents: np.ndarray
    table: list[np.ndarray]
    decoded: list[Texture]
    """The textures packed (held, so that a key naming their ids stays valid)."""

    @classmethod
    def pack(cls, frame: FrameShading, mode: int, derivatives: bool) -> _SceneTables:
        g, table, settings = frame.geometry, frame.table, frame.settings
        items = len(g.materials)
        item_ref = np.full((items, len(fk.SLOTS)), -1, np.int64)
        mapped = np.zeros(items, bool)
        refs: list[np.ndarray] = []
        textures: list[Texture] = []
        summed_area: list[bool] = []
        ref_index: dict[tuple[int, str], int] = {}
        texture_index: dict[int, int] = {}
        if mode != fk.NORMALS:
            for i, material in enumerate(g.materials):
                if not material.textures:
                    continue
                mapped[i] = True
                used_sets = sorted(
                    {min(texcoord_of(r), len(g.uvs) - 1) for r in material.textures.values()}
                )
                for name, ref in material.textures.items():
                    key = (id(material), name)
                    if key not in ref_index:
                        tex = decode_texture(
                            ref.image, srgb=ref.srgb, max_pixels=frame.maps.max_texture_pixels
                        )
                        if id(tex) not in texture_index:
                            texture_index[id(tex)] = len(textures)
                            textures.append(tex)
                            summed_area.append(False)
                        t = texture_index[id(tex)]
                        row = _pack_ref(
                            ref, t, settings.texture_filter, derivatives, used_sets, len(g.uvs)
                        )
                        summed_area[t] |= row[1] == FILTERS.index("summed_area")
                        ref_index[key] = len(refs)
                        refs.append(row)
                    item_ref[i, fk.SLOTS.index(name)] = ref_index[key]
        active = np.flatnonzero((item_ref >= 0).any(axis=0))
        slot_col = np.full(len(fk.SLOTS), -1, np.int64)
        slot_col[active] = np.arange(active.size)
        tangents = g.tangents.T if bool(mapped.any()) else np.zeros((4, 1), np.float32)
        terms = table.item_terms
        return cls(
            faces=_ro(g.faces, np.int64),
            face_item=_ro(g.face_material, np.int64),  # the kernel's "item": a material slot
            positions=_ro(frame.positions, np.float32),
            normals=_ro(frame.normals, np.float32),
            colors=_ro(frame.colors, np.float32),
            mapped=_ro(mapped, bool),
            item_ref=_ro(item_ref, np.int64),
            active=_ro(active, np.int64),
            slot_col=_ro(slot_col, np.int64),
            refs=_ro(np.array(refs).reshape(-1, fk.REF_FIELDS), np.float64),
            textures=_Textures.pack(textures, summed_area),
            uvs=_ro(np.stack([u.T for u in g.uvs]), np.float32),
            tangents=_ro(tangents, np.float32),
            table=[
                _ro(table.base, np.float32),
                _ro(table.metallic, np.float32),
                _ro(table.roughness, np.float32),
                _ro(table.emissive, np.float32),
                _ro(table.ka, np.float32),
                _ro(table.kd, np.float32),
                _ro(table.ks, np.float32),
                _ro(table.ke, np.float32),
                _ro(table.shininess, np.float32),
                _ro(table.blend, bool),
                _ro(table.unlit, bool),
                _ro(table.mask_cutoff, np.float32),
                _ro(
                    np.concatenate(
                        [getattr(terms, f) for f in ("ka", "kd", "ks", "ke")]
                        + [terms.shininess[None]]
                    ),
                    np.float32,
                ),
                _ro(table.pbr, bool),
                _ro(table.ior_f0, np.float32),
                _ro(table.specular, np.float32),
                _ro(table.specular_color, np.float32),
            ],
            decoded=textures,
        )


def _decoded_textures(frame: FrameShading, mode: int) -> tuple[int, ...]:
    """The ids of the textures :meth:`_SceneTables.pack` would pack, in its order (lookups
    in the texture cache: a texture decoded again is another object, another key)."""
    if mode == fk.NORMALS:
        return ()
    limit = frame.maps.max_texture_pixels
    return tuple(
        id(decode_texture(ref.image, srgb=ref.srgb, max_pixels=limit))
        for m in frame.geometry.materials
        for ref in m.textures.values()
    )


def _no_memo(key: Hashable, build: Callable[[], _SceneTables]) -> _SceneTables:
    return build()


class FusedShading:
    """A frame's shading by the fused kernel: :meth:`for_frame` packs the tables (or says the
    frame is not one the kernel serves), :meth:`shade` runs it on a visibility buffer."""

    def __init__(
        self,
        frame: FrameShading,
        mode: int,
        has_mask: bool,
        derivatives: bool,
        memo: Memo | None = None,
    ):
        settings = frame.settings
        self.mode = mode
        self.derivatives = derivatives
        self.has_colors = frame.has_colors
        self.has_mask = has_mask
        key = (
            "fused_scene_tables",
            mode,
            settings.texture_filter,
            settings.reflectance,
            derivatives,
            frame.maps.max_texture_pixels,
            _decoded_textures(frame, mode),
        )
        self.scene = (memo or _no_memo)(key, lambda: _SceneTables.pack(frame, mode, derivatives))
        camera = frame.camera
        self.eye = _ro(camera.eye, np.float32)
        self.back = _ro(-camera.forward.astype(np.float32), np.float32)
        self.orthographic = camera.kind == "orthographic"
        lit = mode == fk.PHONG
        self.lights = _ro(pack_lights(frame.lights if lit else []), np.float64)
        self.blinn = settings.reflectance == "blinn_phong"
        self.ambient = _ro(frame.ambient, np.float32)
        self._pack_shadows(frame, lit)
        self._pack_environment(frame, lit)
        self.ibl = ibl_kernel_args(frame.ibl_environment if lit else None)

    @classmethod
    def for_frame(
        cls,
        frame: FrameShading,
        mode_name: str,
        has_mask: bool,
        derivatives: bool,
        memo: Memo | None = None,
    ) -> FusedShading | None:
        """The fused shading of ``frame``, or None where the kernel does not serve it.

        ``memo(key, build)``: where the tables of the frame's geometry, materials and textures
        are kept across frames (renderer.pipeline.prepared.PreparedScene.memo, for the
        geometry it prepared); None packs them afresh."""
        if resolve_kernels() != "numba" or mode_name not in FUSED_MODES:
            return None
        if frame.projectors:  # photos replace terms in the chunk loop (shading/projectors.py)
            return None
        if any(map(gltf_transmissive, frame.geometry.materials)):
            return None  # K_D weighted by 1 − τ per pixel in the maps (shading/texturing.py)
        if any(
            p and layered(m) for m, p in zip(frame.geometry.materials, frame.table.pbr, strict=True)
        ):
            return None  # clear coat and sheen over the base (shading/layers.py)
        mode = FUSED_MODES[mode_name]
        if mode != fk.NORMALS:
            for m in frame.geometry.materials:
                if m.solid_texture is not None or not set(m.textures) <= set(fk.SLOTS):
                    return None
        return cls(frame, mode, has_mask, derivatives, memo)

    def _pack_shadows(self, frame: FrameShading, lit: bool) -> None:
        n_lights = self.lights.shape[0]
        light_maps = np.zeros((n_lights, 2), np.int64)
        rows: list[np.ndarray] = []
        depths: list[np.ndarray] = []
        if lit and frame.shadow_maps is not None:
            for i, maps in enumerate(frame.shadow_maps):
                light_maps[i] = len(rows), len(maps)
                for m in maps:
                    rows.append(
                        np.concatenate(
                            [
                                m.view.ravel(),
                                m.projection.ravel(),
                                [float(m.perspective), m.normal_offset],
                            ]
                        )
                    )
                    depths.append(m.depth)
        self.light_maps = _ro(light_maps, np.int64)
        self.shadow_maps = _ro(np.array(rows).reshape(-1, fk.SHADOW_FIELDS), np.float64)
        self.shadow_depths = _ro(
            np.stack(depths) if depths else np.zeros((0, 1, 1), np.float32), np.float32
        )

    def _pack_environment(self, frame: FrameShading, lit: bool) -> None:
        env = frame.environment if lit else None
        if env is None:
            self.env = [
                _ro(np.zeros((0, 4), np.float32), np.float32),
                _ro(np.zeros(1, np.int64), np.int64),
                _ro(np.ones(1, np.int32), np.int32),
                _ro(np.ones(1, np.int32), np.int32),
                np.float32(0.0),
                np.float32(1.0),
                np.float32(0.0),
            ]
            return
        pyr = env.texture.pyramid
        self.env = [
            _ro(pyr.texels, np.float32),
            _ro(pyr.offsets, np.int64),
            _ro(pyr.widths, np.int32),
            _ro(pyr.heights, np.int32),
            np.float32(env.rotation_deg / 360.0),
            np.float32(env.intensity),
            np.float32(env.width / np.pi),
        ]

    def shade(self, vis: Visibility) -> ShadedPixels:
        """Colours, normals and mask coverage of the K covered pixels of ``vis``."""
        from renderer.shading.shader import ShadedPixels

        k = vis.triangle.shape[0]
        rgba = np.empty((4, k), np.float32)
        normals = np.empty((3, k), np.float32)
        keep = np.empty(k, bool)
        if k == 0:
            return ShadedPixels(rgba, normals, keep)
        if self.derivatives and vis.dbary_dx is not None and vis.dbary_dy is not None:
            dx, dy = _ro(vis.dbary_dx, np.float32), _ro(vis.dbary_dy, np.float32)
        else:
            dx = dy = _NO_DERIVATIVES
        sc = self.scene
        t = sc.textures
        fk.shade_kernel(
            self.mode,
            _ro(vis.triangle, np.int64),
            _ro(vis.bary, np.float32),
            dx,
            dy,
            _ro(vis.front, bool),
            sc.faces,
            sc.face_item,
            sc.positions,
            sc.normals,
            sc.colors,
            self.has_colors,
            sc.uvs,
            sc.tangents,
            *sc.table,
            self.has_mask,
            sc.mapped,
            sc.item_ref,
            sc.active,
            sc.slot_col,
            sc.refs,
            t.texels,
            t.texel_start,
            t.level_start,
            t.offsets,
            t.widths,
            t.heights,
            t.sat,
            t.sat_start,
            t.sat_size,
            self.eye,
            self.back,
            self.orthographic,
            self.lights,
            self.blinn,
            self.ambient,
            self.shadow_maps,
            self.shadow_depths,
            self.light_maps,
            *self.env,
            *self.ibl,
            block_order_step(k),
            rgba,
            normals,
            keep,
        )
        return ShadedPixels(rgba, normals, keep)


_NO_DERIVATIVES = kernel_input(np.zeros((0, 3), np.float32), np.float32)


def _pack_ref(
    ref: TextureRef,
    texture: int,
    setting: str,
    derivatives: bool,
    used_sets: list[int],
    n_sets: int,
) -> np.ndarray:
    """One row of fused_kernels' reference table (REF_FIELDS float64)."""
    kind = _effective_filter(filter_for_sampler(ref.sampler, setting), derivatives, 0.0)
    k = texcoord_of(ref)
    k = k if k < n_sets else 0  # sample_ref: a missing set falls back to set 0 ...
    if k not in used_sets:  # ... which _pixel_surface aliases to the first set in use
        k = used_sets[0]
    row = np.zeros(fk.REF_FIELDS)
    row[:6] = (
        texture,
        FILTERS.index(kind),
        WRAP_MODES.index(ref.sampler.wrap_s),
        WRAP_MODES.index(ref.sampler.wrap_t),
        k,
        ref.transform is not None,
    )
    if ref.transform is not None:
        m = ref.transform.matrix()
        lin = m[:2, :2].T.astype(np.float32)
        row[6:10] = lin.ravel()
        row[10:12] = m[:2, 2].astype(np.float32)
    row[fk.SCALE] = ref.scale
    return row
