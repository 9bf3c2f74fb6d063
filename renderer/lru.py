"""A thread-safe least-recently-used cache bounded by entries and by bytes: the one bookkeeping
behind the per-process texture cache (:class:`renderer.textures.texture.TextureCache`) and scene
cache (:class:`renderer.loading.SceneCache`)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class BoundedLRU(Generic[K, V]):
    """Values by key; least recently used ones are dropped while there are more than
    ``max_entries`` or they hold more than ``max_bytes`` together.

    Args:
        nbytes: the bytes a value holds, measured again at every eviction check (a value may
            grow after it is stored: a texture builds its pyramid lazily).
        keep_oversized: the rule for a value alone over ``max_bytes``: True keeps the most
            recent entry whatever its size (one oversized texture is not decoded again at
            each use within a render); False never stores it (a scene too big for the budget
            leaves the others in place).
        max_entries, max_bytes: the bounds.
    """

    def __init__(
        self,
        nbytes: Callable[[V], int],
        *,
        keep_oversized: bool,
        max_entries: int,
        max_bytes: int,
    ):
        self.nbytes = nbytes
        self.keep_oversized = keep_oversized
        self.max_entries = max_entries
        self.max_bytes = max_bytes
        self._entries: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: K) -> V | None:
        """The value stored under ``key`` (now the most recent), or None (a miss)."""
        with self._lock:
            value = self._entries.get(key)
            if value is None:
                self.misses += 1
                return None
            self.hits += 1
            self._entries.move_to_end(key)
            self._evict()
            return value

    def put(self, key: K, value: V) -> V:
        """Stores ``value`` under ``key`` and returns it, or returns the value another thread
        stored under it first."""
        if not self.keep_oversized and self.nbytes(value) > self.max_bytes:
            return value
        with self._lock:
            existing = self._entries.get(key)
            if existing is not None:
                return existing
            self._entries[key] = value
            self._evict()
            return value

    def _held(self) -> int:
        return sum(self.nbytes(v) for v in self._entries.values())

    def _evict(self) -> None:
        floor = 1 if self.keep_oversized else 0
        while len(self._entries) > self.max_entries or (
            len(self._entries) > floor and self._held() > self.max_bytes
        ):
            self._entries.popitem(last=False)

    def clear(self) -> None:
        """Drops every entry and zeroes the counters."""
        with self._lock:
            self._entries.clear()
            self.hits = self.misses = 0

    def info(self) -> dict[str, int]:
        """``hits``, ``misses``, ``entries`` and ``bytes`` held now."""
        with self._lock:
            return {
                "hits": self.hits,
                "misses": self.misses,
                "entries": len(self._entries),
                "bytes": self._held(),
            }
