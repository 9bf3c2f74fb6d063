"""Materials in the shading stage: per-material constant tables and the Phong terms at pixels.

:class:`MaterialTable` holds every material slot's constants (M slots, colours (3, M));
:func:`surface_terms` / :func:`material_terms` evaluate the README's Phong mapping
(:mod:`renderer.shading.phong`) at N points by gathering from it, so no loop runs over
materials; :func:`combine` weighs the light sums with the terms.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from renderer.kernels import kernel_input, resolve_kernels
from renderer.shading import materials_kernels, phong
from renderer.shading.pbr import uses_pbr

if TYPE_CHECKING:
    from renderer.pipeline.geometry import WorldGeometry
    from renderer.shading.lighting import LightSums


@dataclass
class MaterialTable:
    """Constant material terms per material slot (M slots: the geometry's materials),
    colours as (3, M); NaN in an override means "not overridden"."""

    base: np.ndarray  # (4, I) base colour factor
    metallic: np.ndarray  # (I,)
    roughness: np.ndarray  # (I,)
    emissive: np.ndarray  # (3, I)
    ka: np.ndarray  # (3, I) override or NaN
    kd: np.ndarray
    ks: np.ndarray
    ke: np.ndarray
    shininess: np.ndarray  # (I,) override or NaN
    unlit: np.ndarray  # (I,) bool
    double_sided: np.ndarray  # (I,) bool
    blend: np.ndarray  # (I,) bool: alpha_mode "blend" (others are opaque once drawn)
    transmissive: np.ndarray  # (I,) bool: drawn by the transmission pass (Material.transmissive)
    mask_cutoff: np.ndarray  # (I,) alpha cutoff of "mask" materials, NaN for the others
    pbr: np.ndarray  # (I,) bool: drawn with the PBR BRDF (renderer.shading.pbr.uses_pbr)
    ior_f0: np.ndarray  # (I,) ((ior − 1) / (ior + 1))²: the PBR dielectric's F0 before specular
    specular: np.ndarray  # (I,) KHR_materials_specular's factor (dielectric F90)
    specular_color: np.ndarray  # (3, I) its colour factor (scales the dielectric F0)

    @functools.cached_property
    def item_terms(self) -> SurfaceTerms:
        """The Phong terms of each slot without vertex colours or maps, (C, M): computed once
        per frame, gathered per pixel."""
        return material_terms(
            self, np.arange(self.base.shape[1]), self.base, self.metallic, self.roughness
        )

    @classmethod
    def from_geometry(cls, geometry: WorldGeometry, reflectance: str = "phong") -> MaterialTable:
        """The table of the geometry's materials: slot i is ``geometry.materials[i]``, what
        ``geometry.face_material`` indexes; ``reflectance`` (the setting) picks each slot's
        model."""
        mats = geometry.materials
        n = len(mats)

        pbr = [uses_pbr(m, reflectance) for m in mats]

        def override(key: str, size: int) -> np.ndarray:
            # PBR slots have no Phong terms to override (reflectance "pbr" ignores them)
            out = np.full((size, n), np.nan, np.float32)
            for i, m in enumerate(mats):
                if key in m.phong and not pbr[i]:
                    out[:, i] = np.broadcast_to(np.asarray(m.phong[key], np.float32), (size,))
            return out

        return cls(
            base=np.array([np.asarray(m.base_color, np.float32) for m in mats], np.float32)
            .reshape(n, 4)
            .T.copy(),
            metallic=np.array([m.metallic for m in mats], np.float32),
            roughness=np.array([m.roughness for m in mats], np.float32),
            emissive=np.array([np.asarray(m.emissive, np.float32) for m in mats], np.float32)
            .reshape(n, 3)
            .T.copy(),
            ka=override("ka", 3),
            kd=override("kd", 3),
            ks=override("ks", 3),
            ke=override("ke", 3),
            shininess=override("shininess", 1)[0],
            unlit=np.array([m.unlit for m in mats], bool),
            double_sided=np.array([m.double_sided for m in mats], bool),
            blend=np.array([m.alpha_mode == "blend" for m in mats], bool),
            transmissive=np.array([m.transmissive for m in mats], bool),
            mask_cutoff=np.array(
                [m.alpha_cutoff if m.alpha_mode == "mask" else np.nan for m in mats], np.float32
            ),
            pbr=np.array(pbr, bool),
            ior_f0=np.array([((m.ior - 1) / (m.ior + 1)) ** 2 for m in mats], np.float32),
            specular=np.array([m.specular for m in mats], np.float32),
            specular_color=np.array(
                [np.asarray(m.specular_color, np.float32) for m in mats], np.float32
            )
            .reshape(n, 3)
            .T.copy(),
        )


@dataclass
class SurfaceTerms:
    """Phong terms at N points: colours (3, N), ``alpha`` and ``shininess`` (N,); the
    (mapped) ``metallic`` and ``roughness`` (N,) they came from, which the PBR BRDF reads."""

    base: np.ndarray
    alpha: np.ndarray
    ka: np.ndarray
    kd: np.ndarray
    ks: np.ndarray
    ke: np.ndarray
    shininess: np.ndarray
    unlit: np.ndarray
    metallic: np.ndarray
    roughness: np.ndarray

    def take(self, index: np.ndarray) -> SurfaceTerms:
        """The terms at points ``index`` (N',); a broadcast view when all are the same."""
        if index.size and index.min() == index.max():
            i = int(index[0])
            return SurfaceTerms(
                *(
                    np.broadcast_to(
                        getattr(self, f.name)[..., i : i + 1],
                        getattr(self, f.name).shape[:-1] + index.shape,
                    )
                    for f in fields(self)
                )
            )
        return SurfaceTerms(*(getattr(self, f.name)[..., index] for f in fields(self)))


def surface_terms(
    table: MaterialTable, slot: np.ndarray, vertex_color: np.ndarray | None
) -> SurfaceTerms:
    """The README's material mapping evaluated per point (texture maps come on top, in
    :class:`renderer.shading.texturing.MaterialMaps`).

    Args:
        table: per-slot constants.
        slot: (N,) material slot of each point.
        vertex_color: (4, N) interpolated vertex colour, or None (white).
    """
    if vertex_color is None:
        return table.item_terms.take(slot)  # constant per slot: gathered
    base = table.base[:, slot] * vertex_color
    return material_terms(table, slot, base, table.metallic[slot], table.roughness[slot])


def material_terms(
    table: MaterialTable,
    slot: np.ndarray,
    base: np.ndarray,
    metallic: np.ndarray,
    roughness: np.ndarray,
) -> SurfaceTerms:
    """The Phong terms (:mod:`renderer.shading.phong`) at N points of material slots ``slot`` from
    their base colour (4, N), metallic and roughness (N,), the slots' overrides taking
    precedence; only the terms no override replaces are computed."""
    if resolve_kernels() == "numba":
        return _material_terms_numba(table, slot, base, metallic, roughness)
    n = slot.shape[0]
    uniform = n > 0 and slot.min() == slot.max()

    def pick(ovr: np.ndarray, default) -> np.ndarray:  # noqa: ANN001 - array or a thunk
        if uniform:
            o = ovr[..., int(slot[0])]
            if not np.isnan(o).any():
                return np.broadcast_to(np.asarray(o, np.float32)[..., None], o.shape + (n,))
            value = default() if callable(default) else default
            return np.asarray(value, np.float32)
        value = default() if callable(default) else default
        o = ovr[..., slot]
        return np.where(np.isnan(o), value, o).astype(np.float32)

    rgb = base[:3]
    kd = phong.diffuse(rgb, metallic)
    kd_final = pick(table.kd, kd)
    ka = (
        pick(table.ka, kd_final if not np.isnan(table.kd[:, slot[:1]]).any() else kd)
        if uniform
        else pick(table.ka, np.where(np.isnan(table.kd[:, slot]), kd, kd_final))
    )
    alpha = np.where(table.blend[slot], base[3], 1.0)
    return SurfaceTerms(
        base=rgb.astype(np.float32, copy=False),
        alpha=alpha.astype(np.float32),
        ka=ka,
        kd=kd_final,
        ks=pick(table.ks, lambda: phong.specular(rgb, metallic)),
        ke=pick(table.ke, lambda: table.emissive[:, slot]),
        shininess=pick(table.shininess, lambda: phong.shininess(roughness)),
        unlit=table.unlit[slot],
        metallic=np.broadcast_to(np.asarray(metallic, np.float32), (n,)),
        roughness=np.broadcast_to(np.asarray(roughness, np.float32), (n,)),
    )


def combine(terms: SurfaceTerms, sums: LightSums, ambient: np.ndarray) -> np.ndarray:
    """I = K_E + K_A I_AL + K_D ΣD + K_S ΣS, (3, N) float32; unlit points take the base colour."""
    if resolve_kernels() == "numba":
        return _combine_numba(terms, sums, ambient)
    lit = terms.ke + terms.ka * ambient[:, None] + terms.kd * sums.diffuse
    lit += terms.ks * sums.specular
    if terms.unlit.any():
        lit = np.where(terms.unlit, terms.base, lit)
    return lit.astype(np.float32, copy=False)


def _material_terms_numba(
    table: MaterialTable,
    slot: np.ndarray,
    base: np.ndarray,
    metallic: np.ndarray,
    roughness: np.ndarray,
) -> SurfaceTerms:
    n = slot.shape[0]
    colours = [np.empty((3, n), np.float32) for _ in range(4)]
    shininess, alpha = np.empty(n, np.float32), np.empty(n, np.float32)
    unlit = np.empty(n, bool)
    rgba = kernel_input(np.broadcast_to(base, (4, n)), np.float32)
    metallic = kernel_input(np.broadcast_to(metallic, (n,)), np.float32)
    roughness = kernel_input(np.broadcast_to(roughness, (n,)), np.float32)
    materials_kernels.material_terms_kernel(
        rgba,
        metallic,
        roughness,
        kernel_input(slot, np.int64),
        table.kd,
        table.ka,
        table.ks,
        table.ke,
        table.shininess,
        np.ascontiguousarray(table.emissive, np.float32),
        table.blend,
        table.unlit,
        *colours,
        shininess,
        alpha,
        unlit,
    )
    ka, kd, ks, ke = colours
    return SurfaceTerms(rgba[:3], alpha, ka, kd, ks, ke, shininess, unlit, metallic, roughness)


def _combine_numba(terms: SurfaceTerms, sums: LightSums, ambient: np.ndarray) -> np.ndarray:
    n = sums.diffuse.shape[1]
    out = np.empty((3, n), np.float32)
    columns = [
        kernel_input(np.broadcast_to(getattr(terms, f), (3, n)), np.float32, shared=True)
        for f in COMBINED
    ]
    if len({c.shape[1] for c in columns}) > 1:  # some shared, some not: all per point
        columns = [kernel_input(np.broadcast_to(c, (3, n)), np.float32) for c in columns]
    materials_kernels.combine_kernel(
        *columns,
        kernel_input(terms.unlit, bool, shared=True),
        kernel_input(sums.diffuse, np.float32),
        kernel_input(sums.specular, np.float32),
        kernel_input(ambient, np.float32),
        out,
    )
    return out


COMBINED = ("base", "ka", "kd", "ks", "ke")
"""The terms combine() reads, in the kernel's argument order."""
