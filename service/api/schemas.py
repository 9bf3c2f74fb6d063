"""Schemas of the API's bodies. ``settings`` is the renderer's own :class:`RenderSettings`
(one model for the library, the CLI and the API); the native scene's schema is the
renderer's ``native_schema()``; a job is the store's own :class:`~service.core.store.Job`
(one model for the row and the API), a problem the problem builder's
:class:`~service.core.problems.Problem`; the rest is what the service adds."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from service.core.problems import Problem, ProblemItem
from service.core.store import Job, JobStatus

__all__ = ["Job", "JobStatus", "Problem", "ProblemItem"]


class GltfScene(BaseModel):
    """A glTF 2.0 JSON document; buffers and images as ``data:`` URIs."""

    model_config = ConfigDict(extra="forbid")
    gltf: dict[str, Any] = Field(..., description="the glTF JSON document")


class GlbScene(BaseModel):
    """A binary glTF (.glb) file, base64-encoded."""

    model_config = ConfigDict(extra="forbid")
    glb: str = Field(
        ...,
        description="base64 of the .glb file",
        json_schema_extra={"contentEncoding": "base64", "contentMediaType": "model/gltf-binary"},
    )


class JobList(BaseModel):
    """A page of jobs, newest first (AIP-158)."""

    jobs: list[Job]
    next_page_token: str = Field(
        ..., description="pass as page_token for the next page; empty on the last page"
    )


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Ready(BaseModel):
    status: Literal["ready", "starting", "unavailable"]
    workers: int
    in_flight: int
    queued_jobs: int


EXAMPLE_NATIVE = {
    "meshes": [{"type": "sphere", "radius": 1.0, "material": 0}],
    "materials": [{"color": [0.8, 0.2, 0.2, 1.0]}],
    "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
}


def _triangle_gltf() -> dict[str, Any]:
    """A one-triangle glTF (buffer as a data: URI) seen by a camera 2 m away."""
    import base64
    import struct

    positions = struct.pack("<9f", -0.5, -0.5, 0.0, 0.5, -0.5, 0.0, 0.0, 0.5, 0.0)
    uri = "data:application/octet-stream;base64," + base64.b64encode(positions).decode()
    return {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0, 0, 2]}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "material": 0}]}],
        "materials": [
            {
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.2, 0.6, 1.0, 1.0],
                    "metallicFactor": 0.0,
                }
            }
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "VEC3",
                "min": [-0.5, -0.5, 0.0],
                "max": [0.5, 0.5, 0.0],
            }
        ],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "buffers": [{"byteLength": 36, "uri": uri}],
    }


EXAMPLE_GLTF = _triangle_gltf()

EXAMPLE_LIT = {
    "meshes": [
        {
            "type": "torus",
            "material": 0,
            "translation": [0, 0.4, 0],
            "rotation": [0.5, 0, 0, 0.8660254],
        },
        {"type": "plane", "size": 6, "translation": [0, -0.6, 0], "material": 1},
    ],
    "materials": [
        {"color": [0.9, 0.6, 0.1, 1.0], "metallic": 0.0, "roughness": 0.3},
        {"color": [0.3, 0.35, 0.4, 1.0]},
    ],
    "lights": [{"type": "directional", "direction": [-0.3, -1.0, -0.4], "intensity": 1.0}],
    "camera": {"eye": [0, 1.5, 3.5], "target": [0, 0, 0]},
}

EXAMPLE_SETTINGS = {"width": 256, "height": 256, "shading": "phong", "samples": 4}
