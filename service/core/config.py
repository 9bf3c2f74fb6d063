"""Service configuration from ``RENDER_*`` environment variables (pydantic-settings).

Every limit here is checked before work starts: a request over one is answered 413
(``max_body_bytes``, pixels, samples, triangles, texture pixels) or 429/503 (queue full).
"""

from __future__ import annotations

import os
from functools import cached_property
from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from renderer.settings import Limits


def _split_csv(value: object) -> object:
    """``"a,b"`` → ``["a", "b"]``; lists pass through (env values arrive as strings)."""
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


class ServiceSettings(BaseSettings):
    """The service's settings; each field reads the variable ``RENDER_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="RENDER_", extra="ignore", frozen=True)

    workers: int = Field(2, ge=1, le=256, description="worker processes in the local pool")
    data_dir: Path = Field(Path("data"), description="job database and job outputs")
    max_body_bytes: int = Field(64 * 1024 * 1024, ge=1024, description="request body limit")
    max_width: int = Field(8192, ge=1)
    max_height: int = Field(8192, ge=1)
    max_pixels: int = Field(4096 * 4096, ge=1, description="width × height")
    max_samples: int = Field(16, ge=1, description="supersamples per pixel")
    max_triangles: int = Field(2_000_000, ge=1)
    max_texture_pixels: int = Field(4096 * 4096, ge=1, description="pixels of one texture")
    max_supersampled_pixels: int = Field(64 * 1024 * 1024, ge=1)
    render_seconds: float = Field(120.0, gt=0, description="time limit of one render (504)")
    queue_length: int = Field(
        16, ge=0, description="renders waiting for a worker; also queued jobs (429 beyond)"
    )
    job_retention_seconds: float = Field(
        7 * 24 * 3600.0, gt=0, description="finished jobs and their outputs are deleted after"
    )
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated bearer tokens; empty = no auth"
    )
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated allowed CORS origins"
    )
    body_timeout_seconds: float = Field(
        120.0, gt=0, description="time a client may take to send its request body (408)"
    )
    log_level: str = Field("INFO")
    retry_after_seconds: int = Field(2, ge=1, description="Retry-After when the queue is full")
    worker_retries: int = Field(1, ge=0, le=5, description="reruns of a job whose worker died")
    render_threads: int = Field(
        0,
        ge=0,
        le=64,
        description="kernel threads of each worker; 0 = the cores divided among the workers",
    )

    @field_validator("api_keys", "cors_origins", mode="before")
    @classmethod
    def _csv(cls, value: object) -> object:
        return _split_csv(value)

    @property
    def kernel_threads(self) -> int:
        """Kernel (numba) threads per worker: ``render_threads``, or the cores divided among
        the workers, so that workers × threads never oversubscribes the machine."""
        if self.render_threads:
            return self.render_threads
        return max(1, (os.cpu_count() or 1) // self.workers)

    @cached_property
    def limits(self) -> Limits:
        """The renderer's limits (a frozen dataclass) built from these settings."""
        return Limits(
            max_width=self.max_width,
            max_height=self.max_height,
            max_pixels=self.max_pixels,
            max_samples=self.max_samples,
            max_triangles=self.max_triangles,
            max_texture_pixels=self.max_texture_pixels,
            max_supersampled_pixels=self.max_supersampled_pixels,
        )


def get_settings() -> ServiceSettings:
    """Settings read from the environment now (the app factory calls it once)."""
    return ServiceSettings()
