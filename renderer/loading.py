"""Scenes from request bodies and files: glTF (JSON or GLB) or the native JSON format.

Only the bytes handed in are read: a glTF's relative URIs resolve against ``assets`` (the
files uploaded with it) and nothing else; the service's disk and the network are never used.
"""

from __future__ import annotations

import base64
import binascii
import functools
import gc
import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from renderer.errors import SceneError
from renderer.lru import BoundedLRU
from renderer.scene.model import Scene
from renderer.scene.native import load_native
from renderer.settings import Limits

_Loader = TypeVar("_Loader", bound=Callable[..., Scene])


def without_gc(load: _Loader) -> _Loader:
    """``load`` with Python's cyclic garbage collector paused while it runs.

    A scene of many objects allocates hundreds of thousands of objects (validated models,
    nodes) and no reference cycles; each full collection they trigger walks the whole heap
    (numba's compiled kernels included), which took half of the loading time of 20k cubes.
    Reference counting still frees everything; the collector runs again afterwards.
    """

    @functools.wraps(load)
    def paused(*args: Any, **kwargs: Any) -> Scene:
        if not gc.isenabled():  # nested, or paused by the caller
            return load(*args, **kwargs)
        gc.disable()
        try:
            return load(*args, **kwargs)
        finally:
            gc.enable()

    return paused  # type: ignore[return-value]


@without_gc
def load_scene_document(
    doc: Any,
    assets: Mapping[str, bytes] | None = None,
    limits: Limits | None = None,
    *,
    cancel: Callable[[], bool] | None = None,
) -> Scene:
    """A scene from the JSON ``scene`` field of a request.

    Args:
        doc: ``{"gltf": {...}}``, ``{"glb": "<base64>"}`` or a native scene object.
        assets: uploaded files by name, for a glTF's relative URIs.
        limits: configured limits.
        cancel: polled while the scene loads (a native scene's objects every 4096, a
            glTF's materials, primitives and nodes, see :func:`load_gltf`); a True answer
            raises RenderCancelled.
    """
    if not isinstance(doc, dict):
        raise SceneError(["scene"], "the scene must be a JSON object")
    if "gltf" in doc or "glb" in doc:
        from renderer.scene.gltf import load_gltf

        if len(doc) != 1:
            raise SceneError(["scene"], "a scene is exactly one of {gltf}, {glb} or a native scene")
        if "gltf" in doc:
            if not isinstance(doc["gltf"], dict):
                raise SceneError(["scene", "gltf"], "must be a glTF JSON object")
            return load_gltf(doc["gltf"], assets, limits=limits, cancel=cancel)
        if not isinstance(doc["glb"], str):
            raise SceneError(["scene", "glb"], "must be a base64 string")
        try:
            data = base64.b64decode(doc["glb"], validate=True)
        except (binascii.Error, ValueError):
            raise SceneError(["scene", "glb"], "not valid base64") from None
        return load_gltf(data, assets, limits=limits, cancel=cancel)
    return load_native(doc, limits, cancel=cancel)


@without_gc
def load_scene_bytes(
    data: bytes,
    filename: str = "",
    assets: Mapping[str, bytes] | None = None,
    limits: Limits | None = None,
    *,
    cancel: Callable[[], bool] | None = None,
) -> Scene:
    """A scene from file bytes: ``.glb``, ``.gltf`` or native ``.json`` (sniffed when the
    name says nothing); ``cancel`` as for :func:`load_scene_document`."""
    from renderer.scene.gltf import load_gltf
    from renderer.scene.gltf.container import GLB_MAGIC

    suffix = Path(filename).suffix.lower()
    if data[: len(GLB_MAGIC)] == GLB_MAGIC:
        return load_gltf(data, assets, limits=limits, cancel=cancel)
    if suffix == ".glb" and data.lstrip()[:1] != b"{":
        raise SceneError(
            "/glb/header/magic",
            f"not a GLB file: it starts with {bytes(data[:4])!r}, a GLB with {GLB_MAGIC!r}",
        )
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SceneError(["scene"], f"not a GLB and not valid JSON: {exc}") from None
    if suffix == ".gltf" or (isinstance(doc, dict) and "asset" in doc):
        return load_gltf(doc, assets, limits=limits, cancel=cancel)
    return load_scene_document(doc, assets, limits, cancel=cancel)


@without_gc
def load_scene_file(path: str | Path, limits: Limits | None = None) -> Scene:
    """A scene file on the local disk (CLI use): the files beside a ``.gltf`` are its assets."""
    path = Path(path)
    data = path.read_bytes()
    assets: dict[str, bytes] = {}
    if path.suffix.lower() == ".gltf":
        try:
            doc = json.loads(data)
        except json.JSONDecodeError as exc:
            raise SceneError(["scene"], f"invalid JSON: {exc}") from None
        uris = [b.get("uri") for b in doc.get("buffers", [])] + [
            i.get("uri") for i in doc.get("images", [])
        ]
        for uri in uris:
            if isinstance(uri, str) and not uri.startswith("data:"):
                from urllib.parse import unquote

                candidate = (path.parent / unquote(uri)).resolve()
                if candidate.is_file() and path.parent.resolve() in candidate.parents:
                    assets[uri] = candidate.read_bytes()
    return load_scene_bytes(data, path.name, assets, limits)


def scene_nbytes(scene: Scene) -> int:
    """Bytes a loaded scene holds: its primitives' arrays and its encoded images."""
    total = 0
    for mesh in scene.meshes:
        for p in mesh.primitives:
            arrays = [p.positions, p.indices, p.normals, p.colors, p.tangents, *p.uvs]
            total += sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))
    images = {id(r.image): len(r.image.data) for m in scene.materials for r in m.textures.values()}
    return total + sum(images.values())


class SceneCache(BoundedLRU[bytes, tuple[Scene, int]]):
    """The LRU of scenes loaded from file bytes (:meth:`load`) or inline JSON documents
    (:meth:`load_document`) — (scene, :func:`scene_nbytes`) by :meth:`key` — bounded by
    entries and by the bytes the scenes hold; a scene over ``max_bytes`` is not kept.

    Loading is a pure function of the file, its name's suffix, its assets and the limits, so a
    scene sent again (a client rendering one scene from many cameras) is loaded once. The
    scenes it returns are shared: the renderer never modifies a scene, and neither may callers
    (``dataclasses.replace`` makes a modified copy).
    """

    def __init__(self, max_bytes: int = 64 << 20, max_entries: int = 32):
        super().__init__(
            lambda entry: entry[1],
            keep_oversized=False,
            max_entries=max_entries,
            max_bytes=max_bytes,
        )

    @staticmethod
    def key(
        data: bytes, filename: str, assets: Mapping[str, bytes] | None, limits: Limits | None
    ) -> bytes:
        """SHA-256 over everything the loaded scene depends on."""
        h = hashlib.sha256()
        for part in (Path(filename).suffix.lower().encode(), data, repr(limits).encode()):
            h.update(hashlib.sha256(part).digest())
        for name, blob in sorted((assets or {}).items()):
            h.update(hashlib.sha256(name.encode()).digest() + hashlib.sha256(blob).digest())
        return h.digest()

    def load(
        self,
        data: bytes,
        filename: str = "",
        assets: Mapping[str, bytes] | None = None,
        limits: Limits | None = None,
        *,
        cancel: Callable[[], bool] | None = None,
    ) -> tuple[Scene, bool]:
        """(:func:`load_scene_bytes` of the arguments, whether it came from the cache)."""
        return self._cached(
            lambda: self.key(data, filename, assets, limits),
            lambda: load_scene_bytes(data, filename, assets, limits, cancel=cancel),
        )

    def load_document(
        self,
        doc: Any,
        assets: Mapping[str, bytes] | None = None,
        limits: Limits | None = None,
        *,
        cancel: Callable[[], bool] | None = None,
    ) -> tuple[Scene, bool]:
        """(:func:`load_scene_document` of the arguments, whether it came from the cache):
        the same cache, keyed by the document's canonical JSON (keys sorted), so a scene sent
        again inline is loaded once too. A document that is not plain JSON data (a library
        caller's numpy arrays) is loaded without the cache."""

        def key() -> bytes | None:
            try:
                data = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
            except (TypeError, ValueError):
                return None
            return self.key(data, DOCUMENT_NAME, assets, limits)

        return self._cached(key, lambda: load_scene_document(doc, assets, limits, cancel=cancel))

    def _cached(
        self, key_of: Callable[[], bytes | None], load: Callable[[], Scene]
    ) -> tuple[Scene, bool]:
        """(the scene under ``key_of()``, or ``load()`` kept under it; whether it was kept).
        The key is computed only when the cache keeps anything; None: not cacheable."""
        key = key_of() if self.max_bytes > 0 and self.max_entries > 0 else None
        if key is None:
            return load(), False
        entry = self.get(key)
        if entry is not None:
            return entry[0], True
        scene = load()
        self.put(key, (scene, scene_nbytes(scene)))
        return scene, False


DOCUMENT_NAME = "inline.scene-document"
"""The file name :meth:`SceneCache.load_document` keys documents under (its suffix is in the
key: a file of the same bytes is another entry)."""


SCENE_CACHE = SceneCache()
"""The process-wide scene cache the service's workers load uploaded scene files and inline
scene documents through."""
