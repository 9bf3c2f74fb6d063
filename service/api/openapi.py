"""The OpenAPI document: FastAPI's, plus the request bodies the routes read by hand (three
forms per render endpoint, Drake's form) with their component schemas and examples."""

from __future__ import annotations

import copy
import json
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import TypeAdapter

from renderer.compare import PRESETS
from renderer.settings import RenderSettings
from service.api import deps
from service.api.schemas import (
    EXAMPLE_GLTF,
    EXAMPLE_LIT,
    EXAMPLE_NATIVE,
    EXAMPLE_SETTINGS,
    GlbScene,
    GltfScene,
    Problem,
)

REF = "#/components/schemas/{model}"

PROBLEM_CONTENT = {"application/problem+json": {"schema": {"$ref": REF.format(model="Problem")}}}

STATUS_TEXT = {
    400: "Malformed request (JSON, multipart, header)",
    401: "Missing or invalid API key (when keys, or a metrics key, are configured)",
    404: "No such job or output",
    408: "The request body took longer than RENDER_BODY_TIMEOUT_SECONDS to arrive",
    409: "The job is not in a state that allows this",
    413: "Over a configured limit (body bytes, pixels, samples, triangles, texture pixels)",
    415: "Unsupported Content-Type",
    422: "Invalid scene or settings",
    429: "Queue full, or over a per-key limit (named in `limit`); see Retry-After",
    500: "A worker died or the service failed",
    503: "The worker pool is not ready; see Retry-After",
    504: "The render passed its time limit",
}


# One example problem per status (built by the service's own builder, so they cannot drift).
_EXAMPLES: dict[int, list[tuple[str, str, str, list]]] = {
    400: [("bad-request", "malformed JSON", "body is not valid JSON: Expecting value", ["body"])],
    401: [("unauthorized", "no key", "a valid API key is required", ["header", "authorization"])],
    404: [("not-found", "unknown job", "no job 'f00'", ["path", "job_id"])],
    408: [("request-timeout", "stalled body", "the body did not arrive within 30 s", ["body"])],
    409: [("conflict", "not finished", "the job is running", ["path", "job_id"])],
    413: [("over-limit", "too wide", "settings.width: width 9000 > 4096", ["settings", "width"])],
    415: [
        ("unsupported-media-type", "text", "Content-Type 'text/plain'", ["header", "content-type"])
    ],
    422: [
        (
            "invalid-settings",
            "bad setting",
            "settings.samples: must be a square",
            ["settings", "samples"],
        ),
        (
            "invalid-scene",
            "missing asset",
            "scene.gltf.images.0.uri: 'a.png' not supplied",
            ["scene", "gltf", "images", 0, "uri"],
        ),
        ("invalid-request", "unknown key", "unknown top-level keys ['x']", ["x"]),
    ],
    429: [("queue-full", "queue full", "every worker is busy; retry later", [])],
    500: [("internal-error", "a bug", "ZeroDivisionError: division by zero", [])],
    503: [("unavailable", "starting", "the worker pool is starting", [])],
    504: [("render-timeout", "too slow", "the render passed its time limit of 120 s", [])],
}


def _problem_examples(code: int) -> dict[str, Any]:
    from service.core.problems import ProblemError

    out = {}
    for slug, summary, detail, loc in _EXAMPLES[code]:
        errors = [{"loc": loc, "msg": detail.split(": ", 1)[-1]}] if loc else []
        value = ProblemError(code, "", detail, errors=errors, slug=slug).body()
        out[slug] = {"summary": summary, "value": value}
    return out


def problem_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` entries for the given statuses, each a problem+json body with an
    example of its own."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        content = {
            "application/problem+json": {
                "schema": {"$ref": REF.format(model="Problem")},
                "examples": _problem_examples(code),
            }
        }
        entry: dict[str, Any] = {"description": STATUS_TEXT[code], "content": content}
        if code in (429, 503):
            entry["headers"] = {
                "Retry-After": {"description": "seconds", "schema": {"type": "integer"}}
            }
        if code == 401:
            entry["headers"] = {"WWW-Authenticate": {"schema": {"type": "string"}}}
        out[code] = entry
    return out


def _map_refs(node: Any, names: dict[str, str]) -> Any:
    """``#/$defs/X`` (or ``#/definitions/X``) refs as ``#/components/schemas/names[X]``."""
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            if (
                key == "$ref"
                and isinstance(value, str)
                and value.startswith(("#/$defs/", "#/definitions/"))
            ):
                out[key] = REF.format(model=names[value.rsplit("/", 1)[-1]])
            else:
                out[key] = _map_refs(value, names)
        return out
    if isinstance(node, list):
        return [_map_refs(v, names) for v in node]
    return node


def _native_schema(existing: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(NativeScene schema, its definitions) with refs into components: a definition the
    settings already have (the camera) is shared, the others are named ``Native…`` once."""
    try:
        from renderer.scene.native import native_schema

        schema = copy.deepcopy(native_schema())
    except ImportError:  # the library predates the native format
        schema = {"type": "object", "title": "NativeScene"}
    defs = schema.pop("$defs", {}) or schema.pop("definitions", {})
    names: dict[str, str] = {}
    for name in defs:
        names[name] = name if name.startswith("Native") else "Native" + name
    for name, definition in defs.items():  # identical to a settings schema: the same name
        if name in existing and _map_refs(definition, {**names, name: name}) == existing[name]:
            names[name] = name
    mapped = {names[n]: _map_refs(d, names) for n, d in defs.items() if names[n] not in existing}
    schema = _map_refs(schema, names)
    schema.setdefault("title", "NativeScene")
    schema.setdefault(
        "description", "A native scene: meshes (primitives or inline), materials, lights, camera."
    )
    return schema, mapped


def _factory_defaults(components: dict[str, Any]) -> None:
    """Pydantic leaves the defaults made by a ``default_factory`` out of a schema; the
    settings' (``ambient``, ``outputs``, the camera's ``target``…) are written in."""
    from renderer.settings import CameraSettings, EnvironmentSettings, WireframeSettings

    for model in (RenderSettings, CameraSettings, EnvironmentSettings, WireframeSettings):
        properties = components.get(model.__name__, {}).get("properties", {})
        for name, info in model.model_fields.items():
            if info.default_factory is not None and name in properties:
                value = info.get_default(call_default_factory=True)
                if hasattr(value, "model_dump"):
                    value = value.model_dump(mode="json")
                properties[name].setdefault("default", value)


def component_schemas() -> dict[str, Any]:
    """Component schemas for the hand-read bodies (settings, scenes, problems)."""
    components: dict[str, Any] = {}
    for model in (RenderSettings, GltfScene, GlbScene, Problem):
        schema = TypeAdapter(model).json_schema(ref_template=REF, mode="validation")
        components.update(schema.pop("$defs", {}))
        components[model.__name__] = schema
    native, native_defs = _native_schema(components)
    components.update(native_defs)
    _factory_defaults(components)  # after the native scene shares the camera's schema
    components["NativeScene"] = native
    components["Scene"] = {
        "title": "Scene",
        "description": "exactly one of: a glTF document, a base64 GLB, a native scene",
        "oneOf": [
            {"$ref": REF.format(model="GltfScene")},
            {"$ref": REF.format(model="GlbScene")},
            {"$ref": REF.format(model="NativeScene")},
        ],
    }
    components["RenderRequest"] = {
        "title": "RenderRequest",
        "type": "object",
        "additionalProperties": False,
        "required": ["scene"],
        "properties": {
            "scene": {"$ref": REF.format(model="Scene")},
            "settings": {"$ref": REF.format(model="RenderSettings")},
        },
    }
    render_request = components["RenderRequest"]
    components["CompareRequest"] = {
        **render_request,
        "title": "CompareRequest",
        "properties": {**render_request["properties"], **COMPARE_PROPERTIES},
    }
    components["RenderMultipart"] = {
        "title": "RenderMultipart",
        "type": "object",
        "required": ["scene"],
        "properties": {
            "scene": {
                "type": "string",
                "format": "binary",
                "description": "a .glb, .gltf or native .json file",
            },
            "assets": {
                "type": "array",
                "items": {"type": "string", "format": "binary"},
                "description": "files a .gltf's relative URIs name",
            },
            "settings": {
                "type": "string",
                "description": "RenderSettings (the RenderSettings schema) as JSON text: a text"
                " field, not a file",
                "examples": ['{"width": 256, "height": 256, "shading": "phong"}'],
            },
        },
    }
    multipart = copy.deepcopy(components["RenderMultipart"])
    multipart["title"] = "CompareMultipart"
    multipart["properties"].update(
        {
            "variants": {
                "type": "string",
                "description": "a JSON list of partial settings, as text",
                "examples": ['[{"shading": "flat"}, {"shading": "phong"}]'],
            },
            "preset": COMPARE_PROPERTIES["preset"],
            "columns": {"type": "string", "description": "cells per row (digits)"},
        }
    )
    components["CompareMultipart"] = multipart
    return components


def render_request_body(jobs: bool) -> dict[str, Any]:
    """The requestBody of ``POST /v1/render`` / ``POST /v1/jobs``: the three forms."""
    settings = dict(EXAMPLE_SETTINGS)
    if jobs:
        settings["outputs"] = ["color.png", "depth.exr", "label.png"]
    return {
        "required": True,
        "content": {
            "application/json": {
                "schema": {"$ref": REF.format(model="RenderRequest")},
                "examples": {
                    "native": {
                        "summary": "a red sphere (native scene)",
                        "value": {"scene": EXAMPLE_NATIVE, "settings": settings},
                    },
                    "gltf": {
                        "summary": "a triangle (glTF JSON with a data: URI buffer)",
                        "value": {"scene": {"gltf": EXAMPLE_GLTF}, "settings": settings},
                    },
                    "lit": {
                        "summary": "a torus on a plane, one light, shadows, Blinn-Phong",
                        "value": {
                            "scene": EXAMPLE_LIT,
                            "settings": {**settings, "shadows": True, "reflectance": "blinn_phong"},
                        },
                    },
                },
            },
            "multipart/form-data": {
                "schema": {"$ref": REF.format(model="RenderMultipart")},
                "encoding": {
                    "settings": {"contentType": "application/json"},
                    "assets": {"contentType": "application/octet-stream"},
                },
            },
            "model/gltf-binary": {
                "schema": {"type": "string", "format": "binary"},
            },
            "model/gltf+json": {
                "schema": {"type": "string", "format": "binary"},
            },
        },
    }


def compare_request_body() -> dict[str, Any]:
    """The requestBody of ``POST /v1/compare``: the render forms plus variants or preset."""
    return {
        "required": True,
        "content": {
            "application/json": {
                "schema": {"$ref": REF.format(model="CompareRequest")},
                "examples": {
                    "preset": {
                        "summary": "every shading mode of a red sphere",
                        "value": {
                            "scene": EXAMPLE_NATIVE,
                            "settings": {"width": 128, "height": 128},
                            "preset": "shading",
                        },
                    },
                    "variants": {
                        "summary": "two settings variants, side by side",
                        "value": {
                            "scene": EXAMPLE_NATIVE,
                            "settings": {"width": 128, "height": 128},
                            "variants": [{"shading": "flat"}, {"shading": "phong", "samples": 4}],
                            "columns": 2,
                        },
                    },
                },
            },
            "multipart/form-data": {
                "schema": {"$ref": REF.format(model="CompareMultipart")},
                "encoding": {
                    "settings": {"contentType": "application/json"},
                    "variants": {"contentType": "application/json"},
                    "assets": {"contentType": "application/octet-stream"},
                },
            },
            "model/gltf-binary": {"schema": {"type": "string", "format": "binary"}},
            "model/gltf+json": {"schema": {"type": "string", "format": "binary"}},
        },
    }


COMPARE_PROPERTIES: dict[str, Any] = {
    "variants": {
        "type": "array",
        "items": {"type": "object"},
        "minItems": 1,
        "description": "partial RenderSettings, each merged over settings (objects field by"
        " field); give this or preset",
    },
    "preset": {
        "type": "string",
        "enum": list(PRESETS),
        "description": "one variant per allowed value of this setting; give this or variants",
    },
    "columns": {
        "type": "integer",
        "minimum": 1,
        "description": "cells per row (default: the ceiling of the square root of the count)",
    },
}


def query_parameters(compare: bool = False) -> list[dict[str, Any]]:
    """The scalar settings as query parameters (only with a ``model/gltf-*`` body); for
    ``compare`` also ``variants`` (JSON text), ``preset`` and ``columns``."""
    props = RenderSettings.model_json_schema()["properties"]
    params = []
    if compare:
        for name, schema in COMPARE_PROPERTIES.items():
            params.append(
                {
                    "name": name,
                    "in": "query",
                    "required": False,
                    "schema": {"type": "string"} if name == "variants" else schema,
                    "description": schema["description"]
                    + ("; JSON text" if name == "variants" else "")
                    + "; only with a model/gltf-binary or model/gltf+json body",
                }
            )
    for name in deps.QUERY_SETTINGS:
        prop = copy.deepcopy(props[name])
        prop.pop("title", None)
        if name == "outputs":
            schema = {"type": "string", "description": "comma-separated output names"}
        elif name == "scene":
            schema = {"type": "integer", "minimum": 0}
        else:
            schema = {
                k: v
                for k, v in prop.items()
                if k in ("type", "enum", "minimum", "exclusiveMinimum", "const")
            }
        default = prop.get("default")
        note = f" (default {json.dumps(default)})" if default is not None else ""
        params.append(
            {
                "name": name,
                "in": "query",
                "required": False,
                "schema": schema,
                "description": f"settings.{name}{note}; only with a model/gltf-binary or "
                "model/gltf+json body (a JSON or multipart body carries its own)",
            }
        )
    return params


def install_openapi(app: FastAPI) -> None:
    """Replaces ``app.openapi`` with one that adds the hand-read bodies' components."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        document = get_openapi(
            title=app.title,
            version=app.version,
            description=app.description,
            routes=app.routes,
            tags=app.openapi_tags,
        )
        components = document.setdefault("components", {})
        schemas = components.setdefault("schemas", {})
        for name, schema in component_schemas().items():
            schemas.setdefault(name, schema)
        components["securitySchemes"] = {
            "bearer": {
                "type": "http",
                "scheme": "bearer",
                "description": "required only when RENDER_API_KEYS is set",
            }
        }
        for item in document.get("paths", {}).values():  # FastAPI's default 422 is ours
            for operation in item.values():
                response = operation.get("responses", {}).get("422", {})
                if "HTTPValidationError" in json.dumps(response):
                    operation["responses"]["422"] = problem_responses(422)[422]
        for unused in ("HTTPValidationError", "ValidationError"):
            schemas.pop(unused, None)
        for path, item in document.get("paths", {}).items():
            if path.startswith("/v1") or path == "/render":
                for operation in item.values():
                    operation["security"] = [{"bearer": []}, {}]
        app.openapi_schema = document
        return document

    app.openapi = openapi  # type: ignore[method-assign]
