"""Per-key quotas and rate limits (``RENDER_KEY_*``, overridden per key name by
``RENDER_KEY_LIMITS``). Over a limit a request is answered 429 problem+json naming the limit
(``limit`` member, ``errors[0].loc == ["limit", NAME]``) with ``Retry-After``.

- ``running_jobs``: renders of a key on workers at once (its running jobs and synchronous
  renders). A synchronous render over it is refused; a job over it waits queued (the
  dispatcher starts other keys' jobs first) and so is never refused for it.
- ``queued_jobs``: jobs of a key waiting at once; ``POST /v1/jobs`` over it is refused.
- ``requests_per_minute`` / ``request_burst``: a token bucket per key over every API request.
- ``pixels_per_hour``: width × height of the renders and jobs a key asked for in the last
  ``RENDER_KEY_PIXELS_WINDOW_SECONDS`` (sliding window).

Job counts come from the job database (shared by replicas); the token bucket, the pixel window
and synchronous renders are counted per replica.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict, deque
from typing import Any

from service.core.config import ServiceSettings
from service.core.keys import Principal
from service.core.problems import ProblemError

SETTING = {
    "running_jobs": "RENDER_KEY_MAX_RUNNING_JOBS",
    "queued_jobs": "RENDER_KEY_MAX_QUEUED_JOBS",
    "requests_per_minute": "RENDER_KEY_REQUESTS_PER_MINUTE",
    "request_burst": "RENDER_KEY_REQUEST_BURST",
    "pixels_per_hour": "RENDER_KEY_PIXELS_PER_HOUR",
}


class Quotas:
    """The limits of each key and what each key used of them (this replica's part)."""

    def __init__(self, settings: ServiceSettings, metrics: Any):
        self.settings = settings
        self.metrics = metrics
        self._buckets: dict[str, tuple[float, float]] = {}  # owner -> (tokens, when)
        self._pixels: dict[str, deque[tuple[float, int]]] = defaultdict(deque)
        self.sync_running: dict[str, int] = defaultdict(int)  # owner -> synchronous renders

    def limits(self, name: str) -> dict[str, float]:
        """The limits of the key named ``name`` (0 = none)."""
        s = self.settings
        limits = {
            "running_jobs": float(s.key_max_running_jobs),
            "queued_jobs": float(s.key_max_queued_jobs),
            "requests_per_minute": float(s.key_requests_per_minute),
            "request_burst": float(s.key_request_burst),
            "pixels_per_hour": float(s.key_pixels_per_hour),
        }
        limits.update(s.key_limits.get(name, {}))
        return limits

    def _refuse(self, who: Principal, limit: str, detail: str, retry_after: float) -> ProblemError:
        self.metrics.key_rejected.labels(who.name, limit).inc()
        return ProblemError(
            429,
            "Limit reached",
            detail,
            errors=[{"loc": ["limit", limit], "msg": f"over {SETTING[limit]}"}],
            headers={"Retry-After": str(max(1, math.ceil(retry_after)))},
            slug="limit-reached",
            extensions={"limit": limit},
        )

    def take_request(self, who: Principal) -> None:
        """One token of the key's bucket, or 429 ``requests_per_minute``."""
        limits = self.limits(who.name)
        rate = limits["requests_per_minute"]
        if not rate:
            return
        burst = limits["request_burst"] or max(rate, 1.0)
        now = time.monotonic()
        tokens, when = self._buckets.get(who.owner, (burst, now))
        tokens = min(burst, tokens + (now - when) * rate / 60.0)
        if tokens < 1.0:
            self._buckets[who.owner] = (tokens, now)
            raise self._refuse(
                who,
                "requests_per_minute",
                f"the key {who.name!r} sent more than {rate:g} requests a minute"
                f" (bursts of {burst:g})",
                (1.0 - tokens) * 60.0 / rate,
            )
        self._buckets[who.owner] = (tokens - 1.0, now)

    def tokens(self, who: Principal) -> float | None:
        limits = self.limits(who.name)
        rate = limits["requests_per_minute"]
        if not rate or who.owner not in self._buckets:
            return None
        burst = limits["request_burst"] or max(rate, 1.0)
        tokens, when = self._buckets[who.owner]
        return min(burst, tokens + (time.monotonic() - when) * rate / 60.0)

    def _window(self, owner: str) -> deque[tuple[float, int]]:
        window = self._pixels[owner]
        cutoff = time.monotonic() - self.settings.key_pixels_window_seconds
        while window and window[0][0] <= cutoff:
            window.popleft()
        return window

    def pixels_used(self, owner: str) -> int:
        return sum(p for _, p in self._window(owner))

    def take_pixels(self, who: Principal, pixels: int) -> None:
        """Counts a render of ``pixels`` against the key's window, or 429 ``pixels_per_hour``."""
        cap = self.limits(who.name)["pixels_per_hour"]
        if not cap:
            return
        span = self.settings.key_pixels_window_seconds
        window = self._window(who.owner)
        used = sum(p for _, p in window)
        if used + pixels > cap:
            retry = span  # one render over the whole allowance never fits
            if pixels <= cap:
                freed, needed = 0, used + pixels - cap
                for when, p in window:
                    freed += p
                    if freed >= needed:
                        retry = when + span - time.monotonic()
                        break
            raise self._refuse(
                who,
                "pixels_per_hour",
                f"the key {who.name!r} asked for {used} pixels in the last {span:g} s; {pixels}"
                f" more would pass its pixels_per_hour limit of {cap:g}",
                retry,
            )
        window.append((time.monotonic(), pixels))

    def check_running(self, who: Principal, running_jobs: int) -> None:
        """A synchronous render while the key has its limit of renders on workers: 429."""
        cap = self.limits(who.name)["running_jobs"]
        busy = running_jobs + self.sync_running[who.owner]
        if cap and busy >= cap:
            raise self._refuse(
                who,
                "running_jobs",
                f"the key {who.name!r} has {busy} renders running; its running_jobs limit is"
                f" {cap:g}",
                self.settings.retry_after_seconds,
            )

    def running_room(self, who: Principal, running_jobs: int) -> int | None:
        """Renders the key may start now (None: no running_jobs limit); 429 when none."""
        self.check_running(who, running_jobs)
        cap = self.limits(who.name)["running_jobs"]
        if not cap:
            return None
        return int(cap - running_jobs - self.sync_running[who.owner])

    def check_queued(self, who: Principal, queued_jobs: int) -> None:
        """A new job while the key has its limit of queued jobs: 429."""
        cap = self.limits(who.name)["queued_jobs"]
        if cap and queued_jobs >= cap:
            raise self._refuse(
                who,
                "queued_jobs",
                f"the key {who.name!r} has {queued_jobs} jobs queued; its queued_jobs limit is"
                f" {cap:g}",
                self.settings.retry_after_seconds,
            )

    def owners_at_running_limit(self, running: dict[str, int], names: dict[str, str]) -> list[str]:
        """Owners whose queued jobs must wait: ``running`` jobs by owner, ``names`` by owner."""
        out = []
        for owner in set(running) | {o for o, n in self.sync_running.items() if n}:
            if not owner:
                continue
            cap = self.limits(names.get(owner, ""))["running_jobs"]
            if cap and running.get(owner, 0) + self.sync_running[owner] >= cap:
                out.append(owner)
        return sorted(out)
