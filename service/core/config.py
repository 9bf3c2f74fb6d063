"""Service configuration from ``RENDER_*`` environment variables (pydantic-settings).

Every limit here is checked before work starts: a request over one is answered 413
(``max_body_bytes``, pixels, samples, triangles, texture pixels) or 429/503 (queue full).
"""

from __future__ import annotations

import os
from dataclasses import fields
from functools import cached_property
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from renderer.settings import Limits
from renderer.textures.texture import TEXTURE_CACHE_BYTES

_LIMITS = Limits()  # the defaults of the limits below

# The per-key limits (``key_<name>`` settings, ``key_limits`` overrides by key name).
KEY_LIMITS = (
    "running_jobs",
    "queued_jobs",
    "requests_per_minute",
    "request_burst",
    "pixels_per_hour",
)


def _split_csv(value: object) -> object:
    """``"a,b"`` → ``["a", "b"]``; lists pass through (env values arrive as strings)."""
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


class ServiceSettings(BaseSettings):
    """The service's settings; each field reads the variable ``RENDER_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="RENDER_", extra="ignore", frozen=True)

    workers: int = Field(
        2,
        ge=1,
        le=256,
        description="worker processes in the local pool; with Dask, renders in flight on it",
    )
    executor: Literal["local", "dask"] = Field(
        "local", description="where renders run: local worker processes or a Dask cluster"
    )
    dask_scheduler: str = Field(
        "", description="the Dask scheduler (tcp://host:port) when executor is dask"
    )
    data_dir: Path = Field(Path("data"), description="job database and job outputs")
    max_body_bytes: int = Field(64 * 1024 * 1024, ge=1024, description="request body limit")
    # The renderer's limits: one definition (renderer.settings.Limits), defaults taken from it.
    max_width: int = Field(_LIMITS.max_width, ge=1)
    max_height: int = Field(_LIMITS.max_height, ge=1)
    max_pixels: int = Field(_LIMITS.max_pixels, ge=1, description="width × height")
    max_samples: int = Field(_LIMITS.max_samples, ge=1, description="supersamples per pixel")
    max_triangles: int = Field(_LIMITS.max_triangles, ge=1)
    max_texture_pixels: int = Field(
        _LIMITS.max_texture_pixels, ge=1, description="pixels of one texture"
    )
    max_supersampled_pixels: int = Field(_LIMITS.max_supersampled_pixels, ge=1)
    max_frames: int = Field(_LIMITS.max_frames, ge=1, description="frames of one batch job")
    max_batch_pixels: int = Field(
        _LIMITS.max_batch_pixels, ge=1, description="width × height summed over a batch's frames"
    )
    max_compare_variants: int = Field(
        _LIMITS.max_compare_variants, ge=1, description="cells of one POST /v1/compare sheet"
    )
    max_compare_pixels: int = Field(
        _LIMITS.max_compare_pixels, ge=1, description="width × height of all a sheet's cells"
    )
    max_visibility_fragments: int = Field(
        _LIMITS.max_visibility_fragments,
        ge=1,
        description="triangles and split pieces of the newell and bsp visibility modes",
    )
    max_shadow_map_size: int = Field(
        _LIMITS.max_shadow_map_size, ge=16, description="texels along a shadow map's side"
    )
    max_json_depth: int = Field(
        64,
        ge=8,
        le=500,
        description="nesting of arrays and objects in any JSON the service reads (400 beyond)",
    )
    texture_cache_bytes: int = Field(
        TEXTURE_CACHE_BYTES,
        ge=0,
        description="decoded textures each worker keeps for later renders; 0 = none kept",
    )
    scene_cache_bytes: int = Field(
        64 * 1024 * 1024,
        ge=0,
        description="loaded scenes (scene files and inline JSON scenes) each worker keeps for"
        " later renders of the same scene; 0 = none kept",
    )
    prepared_cache_bytes: int | None = Field(
        None,
        ge=0,
        description="prepared scenes (a loaded scene's posed world geometry, lights and"
        " shading tables, kept from one frame of it to the next) each worker keeps; unset:"
        " the renderer's default, 256 MiB; 0 = none kept",
    )
    render_seconds: float = Field(120.0, gt=0, description="time limit of one render (504)")
    queue_length: int = Field(
        16, ge=0, description="renders waiting for a worker; also queued jobs (429 beyond)"
    )
    job_retention_seconds: float = Field(
        7 * 24 * 3600.0, gt=0, description="finished jobs and their outputs are deleted after"
    )
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="comma-separated bearer keys, each `name:key` or a plain key; empty = no auth",
    )
    api_keys_file: Path | None = Field(
        None, description="more keys, one `name:key` (or plain key) a line; re-read on SIGHUP"
    )
    admin_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="comma-separated `name:key` keys that see every job"
    )
    metrics_key: str = Field("", description="bearer key /metrics requires; empty = open")
    key_hash_secret: str = Field(
        "", description="HMAC secret of the stored key hashes; empty = made once, kept in the DB"
    )
    key_max_running_jobs: int = Field(
        0, ge=0, description="renders per key on workers (jobs wait, renders 429); 0 = no limit"
    )
    key_max_queued_jobs: int = Field(0, ge=0, description="queued jobs per key; 0 = no limit")
    key_requests_per_minute: float = Field(
        0.0, ge=0, description="API requests per key and minute (token bucket); 0 = no limit"
    )
    key_request_burst: int = Field(
        0, ge=0, description="token bucket size; 0 = one minute's requests"
    )
    key_pixels_per_hour: int = Field(
        0, ge=0, description="width × height rendered per key in the window; 0 = no limit"
    )
    key_pixels_window_seconds: float = Field(
        3600.0, gt=0, description="the window of key_pixels_per_hour"
    )
    key_limits: dict[str, dict[str, float]] = Field(
        default_factory=dict,
        description='per key name overrides, JSON: {"name": {"requests_per_minute": 600}}',
    )
    database_url: str = Field(
        "", description="postgresql://… : a job store shared by replicas; empty = SQLite"
    )
    job_lease_seconds: float = Field(
        30.0, gt=0, description="a running job whose replica stops renewing is re-queued after"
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
    tile_split_pixels: int = Field(
        4 * 1024 * 1024,
        ge=0,
        description=(
            "frames of more pixels (width × height) are split into tiles of rows rendered "
            "side by side by the workers, then stitched; 0 = never split"
        ),
    )
    tiles: int = Field(
        0,
        ge=0,
        le=16,
        description="tiles a split frame is cut into; 0 = 2 per worker (1 worker: none)",
    )

    @model_validator(mode="after")
    def _dask_needs_a_scheduler(self) -> ServiceSettings:
        if self.executor == "dask" and not self.dask_scheduler:
            raise ValueError("RENDER_EXECUTOR=dask needs RENDER_DASK_SCHEDULER=tcp://host:port")
        return self

    @field_validator("api_keys", "admin_keys", "cors_origins", mode="before")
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

    @field_validator("key_limits")
    @classmethod
    def _known_limits(cls, value: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
        for name, limits in value.items():
            unknown = sorted(set(limits) - set(KEY_LIMITS))
            if unknown:
                raise ValueError(f"key_limits.{name}: unknown limits {unknown} ({KEY_LIMITS})")
            if any(v < 0 for v in limits.values()):
                raise ValueError(f"key_limits.{name}: limits are >= 0")
        return value

    @property
    def auth_enabled(self) -> bool:
        """Whether requests need a key (any of the key settings given)."""
        return bool(self.api_keys or self.admin_keys or self.api_keys_file)

    @cached_property
    def limits(self) -> Limits:
        """The renderer's limits (a frozen dataclass) built from these settings."""
        return Limits(**{f.name: getattr(self, f.name) for f in fields(Limits)})


def get_settings() -> ServiceSettings:
    """Settings read from the environment now (the app factory calls it once)."""
    return ServiceSettings()
