"""KHR_materials_variants: the root's variant names and each primitive's ``mappings``
(variant index → material index), what :meth:`renderer.scene.model.Scene.select_variant`
switches between."""

from __future__ import annotations

from renderer.errors import SceneError
from renderer.scene.gltf._json import child, get_array, get_index, get_object, get_objects, get_str

VARIANTS = "KHR_materials_variants"


def parse_variant_names(doc: dict) -> list[str]:
    """The names of ``/extensions/KHR_materials_variants/variants``, in file order ([] when
    the file has none)."""
    extensions = get_object(doc, "extensions", "") or {}
    ext = get_object(extensions, VARIANTS, "/extensions")
    if ext is None:
        return []
    loc = f"/extensions/{VARIANTS}"
    return [
        get_str(variant, "name", f"{loc}/variants/{i}")
        for i, variant in enumerate(get_objects(ext, "variants", loc))
    ]


def parse_variant_mappings(
    obj: dict, loc: str, material_count: int, variant_count: int
) -> dict[int, int]:
    """Primitive ``obj``'s (at ``loc``) mappings: {variant index: material index}.

    Raises:
        SceneError: a mapping without ``material`` or ``variants``, an index out of range, or
            a variant mapped twice in one primitive (the spec forbids it).
    """
    extensions = get_object(obj, "extensions", loc) or {}
    ext = get_object(extensions, VARIANTS, child(loc, "extensions"))
    if ext is None:
        return {}
    eloc = f"{loc}/extensions/{VARIANTS}"
    out: dict[int, int] = {}
    for m, mapping in enumerate(get_objects(ext, "mappings", eloc)):
        mloc = f"{eloc}/mappings/{m}"
        material = get_index(mapping, "material", mloc, material_count, "materials", required=True)
        variants = get_array(mapping, "variants", mloc, required=True)
        if not variants:
            raise SceneError(child(mloc, "variants"), "must list at least one variant")
        for v, variant in enumerate(variants):
            vloc = f"{mloc}/variants/{v}"
            if isinstance(variant, float) and variant.is_integer():
                variant = int(variant)
            if isinstance(variant, bool) or not isinstance(variant, int) or variant < 0:
                raise SceneError(vloc, "must be a variant index (an integer ≥ 0)")
            if variant >= variant_count:
                raise SceneError(
                    vloc,
                    f"refers to variant {variant}, but /extensions/{VARIANTS}/variants has "
                    f"{variant_count}",
                )
            if variant in out:
                raise SceneError(
                    vloc,
                    f"variant {variant} is already mapped by another mapping of this primitive",
                )
            out[variant] = material
    return out
