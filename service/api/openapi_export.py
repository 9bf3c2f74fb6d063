"""The OpenAPI document as bytes (what ``GET /openapi.json`` serves) and
``python -m service.api.openapi_export [PATH]`` to write it (``make openapi``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from fastapi import FastAPI

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"


def openapi_bytes(app: FastAPI) -> bytes:
    """The app's OpenAPI document, serialized deterministically (2-space indent, newline)."""
    return (json.dumps(app.openapi(), indent=2, ensure_ascii=False) + "\n").encode()


def main(argv: list[str] | None = None) -> int:
    from service.core.config import ServiceSettings
    from service.main import create_app

    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else DEFAULT_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(openapi_bytes(create_app(ServiceSettings(log_level="WARNING"))))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
