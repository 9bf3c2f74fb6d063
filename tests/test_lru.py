"""The bounded LRU behind the texture and scene caches: eviction by entries and bytes, and the
one rule that differs (an entry alone over the byte budget: kept or not stored)."""

from __future__ import annotations

from renderer.lru import BoundedLRU


class Blob:
    def __init__(self, size: int):
        self.size = size


def _lru(keep_oversized: bool, max_entries: int = 10, max_bytes: int = 100) -> BoundedLRU:
    return BoundedLRU(
        lambda b: b.size,
        keep_oversized=keep_oversized,
        max_entries=max_entries,
        max_bytes=max_bytes,
    )


def test_least_recently_used_entries_go_first_by_count_and_by_bytes():
    by_count = _lru(True, max_entries=2)
    for key in "abc":
        by_count.put(key, Blob(1))
    assert by_count.get("a") is None and by_count.get("b") is not None
    by_count.put("d", Blob(1))  # b was used after c: c goes
    assert by_count.get("c") is None and by_count.get("b") is not None
    by_bytes = _lru(False, max_bytes=100)
    for key in "abc":
        by_bytes.put(key, Blob(40))
    assert by_bytes.info() == {"hits": 0, "misses": 0, "entries": 2, "bytes": 80}
    assert by_bytes.get("a") is None and by_bytes.get("c").size == 40
    assert (by_bytes.hits, by_bytes.misses) == (1, 1)


def test_sizes_are_measured_again_as_values_grow():
    lru = _lru(True, max_bytes=100)
    a, b = Blob(40), Blob(40)
    lru.put("a", a)
    lru.put("b", b)
    a.size = 70  # a texture that built its pyramid since
    lru.get("b")
    assert lru.get("a") is None and lru.info()["bytes"] == 40


def test_an_oversized_entry_is_kept_alone_or_never_stored_by_the_rule():
    keep = _lru(True, max_bytes=100)
    keep.put("small", Blob(10))
    keep.put("big", Blob(500))
    assert keep.get("big") is not None and keep.get("small") is None  # the most recent stays
    drop = _lru(False, max_bytes=100)
    drop.put("small", Blob(10))
    big = Blob(500)
    assert drop.put("big", big) is big  # handed back, not kept
    assert drop.get("big") is None and drop.get("small") is not None  # the others stay


def test_put_returns_the_value_stored_first_and_clear_empties():
    lru = _lru(True)
    first = lru.put("k", Blob(1))
    assert lru.put("k", Blob(2)) is first
    lru.clear()
    assert lru.info() == {"hits": 0, "misses": 0, "entries": 0, "bytes": 0}
