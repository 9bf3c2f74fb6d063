"""Property-based API tests (schemathesis v4) against a real service: requests generated from
the OpenAPI document with a fixed seed and a bounded number of examples per operation; no
response may be a 5xx or break the document (status codes, content types, headers, bodies).

The service under test has tiny limits (64 × 64 pixels, 4 samples, 20 000 triangles) so that
every generated render that is accepted is quick.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import checks as core_checks
from schemathesis.generation.modes import GenerationMode
from schemathesis.specs.openapi import checks as openapi_checks

from tests.service.conftest import ServiceProcess

CHECKS = [
    core_checks.not_a_server_error,
    openapi_checks.status_code_conformance,
    openapi_checks.content_type_conformance,
    openapi_checks.response_headers_conformance,
    openapi_checks.response_schema_conformance,
]


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    svc = ServiceProcess(
        tmp_path_factory.mktemp("fuzz") / "data",
        workers=2,
        env={
            "RENDER_MAX_PIXELS": "4096",
            "RENDER_MAX_WIDTH": "64",
            "RENDER_MAX_HEIGHT": "64",
            "RENDER_MAX_SAMPLES": "4",
            "RENDER_MAX_TRIANGLES": "20000",
            "RENDER_MAX_TEXTURE_PIXELS": "4096",
            "RENDER_RENDER_SECONDS": "10",
            "RENDER_QUEUE_LENGTH": "64",
            "RENDER_MAX_BODY_BYTES": str(1 << 20),
        },
    ).start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def api_schema(fuzzed):
    return schemathesis.openapi.from_url(fuzzed.url + "/openapi.json")


DOCUMENT = json.loads(
    (Path(__file__).resolve().parents[2] / "openapi" / "openapi.json").read_text()
)
# Every operation with positive examples; the ones with a body also with negative examples
# (bodies that break the document: those must be 4xx, never a 5xx).
OPERATIONS = [
    (path, method, mode)
    for path, item in DOCUMENT["paths"].items()
    for method, operation in item.items()
    for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE)
    if mode == GenerationMode.POSITIVE or "requestBody" in operation
]


@pytest.mark.parametrize(
    ("path", "method", "mode"),
    OPERATIONS,
    ids=[f"{m.upper()} {p} {g.value}" for p, m, g in OPERATIONS],
)
def test_operation_conforms(api_schema, path, method, mode):
    operation = api_schema[path][method.upper()]

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(
        max_examples=25,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def run(case):
        case.call_and_validate(checks=CHECKS, timeout=60)

    run()
