"""Errors raised for bad input, each naming the field, JSON pointer or glTF path at fault.

The service maps them onto RFC 9457 problem+json bodies: ``status`` is the HTTP status,
``errors`` the list of ``{"loc": ..., "msg": ...}`` items.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class RenderInputError(Exception):
    """Base class: the input (scene, settings, upload) is unusable.

    Attributes:
        status: HTTP status the service answers with (422 by default).
        title: one-line summary.
        errors: list of ``{"loc": str | list, "msg": str}`` naming each fault.
    """

    status: int = 422
    title: str = "Invalid input"

    def __init__(self, loc: str | Sequence[Any], msg: str, *, more: list[dict] | None = None):
        self.errors: list[dict[str, Any]] = [{"loc": _loc(loc), "msg": msg}]
        if more:
            self.errors.extend(more)
        super().__init__(f"{_loc_text(self.errors[0]['loc'])}: {msg}")

    @property
    def detail(self) -> str:
        return str(self)


class SceneError(RenderInputError):
    """The scene is malformed (loc: a JSON pointer into the scene or a glTF path)."""

    title = "Invalid scene"


class SettingsError(RenderInputError):
    """A render setting is outside its schema (loc: ``["settings", field, ...]``)."""

    title = "Invalid settings"


class LimitError(RenderInputError):
    """A value is valid but over a configured limit (HTTP 413)."""

    status = 413
    title = "Over a configured limit"


class RenderCancelled(Exception):
    """The render was cancelled cooperatively (checked between tiles)."""


def loc_path(loc: str | Sequence[Any]) -> list[Any]:
    """Any location as a list of path segments from the top of a request (docs/service.md,
    "Errors"): strings, and integers for array indices.

    - a list stays a list (digit strings inside it stay strings; integers stay integers);
    - a glTF JSON pointer (RFC 6901) becomes ``["scene", "gltf", ...]`` — ``/images/0/uri``
      is ``["scene", "gltf", "images", 0, "uri"]`` — whatever the container (a JSON body's
      ``{"gltf"}``, an uploaded ``.gltf``, the JSON chunk of a ``.glb``), and a GLB's own
      structure ``/glb/...`` becomes ``["scene", "glb", ...]``; ``/`` alone is ``["scene"]``;
    - a dotted string (``settings.environment.image``) splits at the dots.
    """
    if not isinstance(loc, str):
        return [p if isinstance(p, int) and not isinstance(p, bool) else str(p) for p in loc]
    if loc.startswith("/"):
        parts = [p.replace("~1", "/").replace("~0", "~") for p in loc[1:].split("/") if p != ""]
        segments: list[Any] = [int(p) if p.isdigit() else p for p in parts]
        if segments[:1] == ["glb"]:
            if segments[1:3] == ["chunks", 0] and len(segments) > 3:
                return ["scene", "gltf", *segments[3:]]
            return ["scene", *segments]
        return ["scene", "gltf", *segments] if segments else ["scene"]
    if not loc:
        return []
    return [int(p) if p.isdigit() else p for p in loc.split(".")]


def _loc(loc: str | Sequence[Any]) -> str | list[Any]:
    return loc if isinstance(loc, str) else list(loc)


def _loc_text(loc: str | list[Any]) -> str:
    return loc if isinstance(loc, str) else ".".join(str(p) for p in loc)
