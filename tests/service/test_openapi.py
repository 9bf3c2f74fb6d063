"""The committed OpenAPI document is the app's, byte for byte, and documents what it sends."""

from __future__ import annotations

import json
from pathlib import Path

from service.api.openapi_export import openapi_bytes
from service.core.config import ServiceSettings
from service.main import create_app

COMMITTED = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"


def test_committed_document_is_the_apps():
    app = create_app(ServiceSettings(log_level="WARNING"))
    assert openapi_bytes(app) == COMMITTED.read_bytes(), (
        "openapi/openapi.json is stale: run `make openapi` and commit it"
    )


def test_served_document_is_the_committed_one(client):
    r = client.get("/openapi.json")
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    assert r.content == COMMITTED.read_bytes()


def test_every_operation_documents_its_errors_and_examples():
    doc = json.loads(COMMITTED.read_text())
    paths = doc["paths"]
    expected = {
        ("/v1/render", "post"): {"200", "400", "413", "415", "422", "429", "504"},
        ("/v1/jobs", "post"): {"202", "400", "413", "415", "422", "429"},
        ("/v1/jobs", "get"): {"200", "400", "401", "422", "429"},
        ("/metrics", "get"): {"200", "401"},
        ("/v1/jobs/{job_id}", "get"): {"200", "404"},
        ("/v1/jobs/{job_id}/outputs/{name}", "get"): {"200", "404", "409"},
        ("/v1/jobs/{job_id}/cancel", "post"): {"200", "404", "409"},
        ("/v1/jobs/{job_id}", "delete"): {"204", "404"},
        ("/render", "post"): {"200", "400", "415", "422"},
        ("/readyz", "get"): {"200", "503"},
    }
    for (path, method), statuses in expected.items():
        documented = set(paths[path][method]["responses"])
        assert statuses <= documented, (path, method, statuses - documented)
    body = paths["/v1/render"]["post"]["requestBody"]["content"]
    assert set(body) >= {"application/json", "multipart/form-data", "model/gltf-binary"}
    assert body["application/json"]["examples"]["native"]["value"]["scene"]["meshes"]
    schemas = doc["components"]["schemas"]
    assert {"RenderSettings", "NativeScene", "GltfScene", "GlbScene", "Problem"} <= set(schemas)
    assert len(schemas["Scene"]["oneOf"]) == 3
    problem = paths["/v1/render"]["post"]["responses"]["422"]["content"]
    assert "application/problem+json" in problem
    # every $ref resolves
    text = COMMITTED.read_text()
    for ref in {part.split('"')[0] for part in text.split('"$ref": "#/components/schemas/')[1:]}:
        assert ref in schemas, ref


def test_every_documented_example_renders(client):
    doc = json.loads(COMMITTED.read_text())
    for path in ("/v1/render", "/v1/jobs"):
        examples = doc["paths"][path]["post"]["requestBody"]["content"]["application/json"]
        assert len(examples["examples"]) >= 3
        for name, example in examples["examples"].items():
            r = client.post(path, json=example["value"])
            assert r.status_code in (200, 202), (path, name, r.text)
            if path == "/v1/render":
                assert r.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_problems_settings_part_and_schema_names_are_documented_once():
    """Each error status has its own example problem (valid against the one shape), the
    multipart settings part is a text field, and no schema is there twice under two names."""
    doc = json.loads(COMMITTED.read_text())
    schemas = doc["components"]["schemas"]
    loc = schemas["ProblemItem"]["properties"]["loc"]
    assert loc["type"] == "array" and "anyOf" in loc["items"]  # strings and integers, never a str
    for path, item in doc["paths"].items():
        for method, operation in item.items():
            if not path.startswith("/v1"):  # Drake's errors are text/plain, /readyz its own
                continue
            for status, response in operation["responses"].items():
                if not status.startswith(("4", "5")):
                    continue
                examples = response["content"]["application/problem+json"]["examples"]
                for example in examples.values():
                    value = example["value"]
                    assert value["status"] == int(status), (path, method, status)
                    assert value["type"].startswith("urn:render-service:problem:")
                    assert all(isinstance(e["loc"], list) for e in value["errors"])
    settings_part = schemas["RenderMultipart"]["properties"]["settings"]
    assert settings_part["type"] == "string"
    assert "format" not in settings_part and "contentMediaType" not in settings_part
    assert not any(name.startswith("NativeNative") for name in schemas)
    bodies = [json.dumps(s, sort_keys=True) for s in schemas.values()]
    assert len(bodies) == len(set(bodies)), "one schema under two names"
    assert "NativeCameraSettings" not in schemas  # the native camera is CameraSettings
