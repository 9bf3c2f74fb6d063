"""Prometheus metrics: requests, latency, render time, queue depth and wait, worker restarts,
client disconnects, disk-full refusals."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram


class Metrics:
    """The service's metrics in their own registry (one per app, so tests can build many)."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "render_http_requests_total",
            "HTTP requests by route template, method and status",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.latency = Histogram(
            "render_http_request_duration_seconds",
            "HTTP request latency by route template",
            ["route"],
            buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120),
            registry=self.registry,
        )
        self.render_seconds = Histogram(
            "render_render_seconds",
            "time a worker spent rendering (load, render, encode), by request kind",
            ["kind"],
            buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120),
            registry=self.registry,
        )
        self.queue_depth = Gauge(
            "render_queue_depth", "renders waiting for a worker", registry=self.registry
        )
        self.in_flight = Gauge(
            "render_in_flight", "renders submitted and not finished", registry=self.registry
        )
        self.jobs_queued = Gauge(
            "render_jobs_queued", "jobs stored as queued", registry=self.registry
        )
        self.worker_restarts = Counter(
            "render_worker_restarts_total",
            "times the worker pool was rebuilt after a worker died",
            registry=self.registry,
        )
        self.rejected = Counter(
            "render_rejected_total",
            "requests refused because the queue was full",
            registry=self.registry,
        )
        self.client_disconnects = Counter(
            "render_client_disconnects_total",
            "requests whose client hung up (499), by stage: upload (mid-body) or render",
            ["stage"],
            registry=self.registry,
        )
        self.queue_wait = Histogram(
            "render_queue_wait_seconds",
            "time from a render's admission (a job's creation) to a worker starting it, by kind",
            ["kind"],
            buckets=(0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 300),
            registry=self.registry,
        )
        self.disk_full = Counter(
            "render_disk_full_total",
            "writes the data disk refused (full, read-only, over quota), by what was written",
            ["what"],
            registry=self.registry,
        )
        # per API key, labelled by the key's name (never the key)
        self.key_requests = Counter(
            "render_key_requests_total",
            "authenticated API requests by key name",
            ["key"],
            registry=self.registry,
        )
        self.key_rejected = Counter(
            "render_key_rejected_total",
            "requests refused (429) by key name and the limit they passed",
            ["key", "limit"],
            registry=self.registry,
        )
        self.key_limit = Gauge(
            "render_key_limit",
            "configured per-key limits (0 = none) by key name",
            ["key", "limit"],
            registry=self.registry,
        )
        self.key_usage = Gauge(
            "render_key_usage",
            "what each key uses of its limits now (jobs: all replicas; the rest: this one)",
            ["key", "limit"],
            registry=self.registry,
        )
