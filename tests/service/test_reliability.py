"""Bounded runs of bench/reliability.py (RELIABILITY.md): hostile input in full, a small load
on the local pool; the full load, the Dask load and the fault rows are bench commands."""

from __future__ import annotations

import sys

from tests.service.conftest import ROOT

sys.path.insert(0, str(ROOT))

from bench import reliability  # noqa: E402


def test_over_100_distinct_hostile_requests_each_a_4xx_problem_and_healthy_after():
    figures = reliability.hostile(limit_s=10.0)
    assert figures["distinct"] >= 100
    assert figures["failures"] == [], figures["failures"]
    assert figures["healthy_after"]


def test_a_small_mixed_load_has_no_5xx_and_429s_carry_retry_after():
    figures = reliability.load("local", ops=60, concurrency=8)
    assert figures["failures"] == [], figures
    assert not any(status.startswith("5") for status in figures["statuses"])
