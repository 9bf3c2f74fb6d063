"""Suite-wide collection order: `make test` runs ``pytest -n 2 --dist loadfile``, whose scheduler
hands whole modules to the two processes in collection order. Alphabetical order left a long
module (test_memory, test_tile_split) to start last and run alone at the end; sorting the
modules by their cost, heaviest first, lets the many short modules fill in at the end instead."""

from __future__ import annotations

import pytest

# Seconds per module from a fresh-clone run's junit (`--junitxml`, load 5-6 on 2 cores, so about
# 2-2.5x the idle figures): only their order matters. A module not listed costs DEFAULT_COST_S
# and runs after these; refresh the table when a module's cost moves by much.
MODULE_COST_S: dict[str, float] = {
    "tests/service/test_jobs.py": 199,
    "tests/service/test_dask.py": 147,
    "tests/test_cli.py": 131,
    "tests/service/test_tile_split.py": 110,
    "tests/service/test_doc_examples.py": 107,
    "tests/service/test_faults.py": 106,
    "tests/service/test_schemathesis.py": 82,
    "tests/service/test_shared_store.py": 82,
    "tests/test_memory.py": 71,
    "tests/service/test_reliability.py": 69,
    "tests/test_compare.py": 64,
    "tests/service/test_keys.py": 40,
    "tests/service/test_disk.py": 40,
    "tests/service/test_limits.py": 40,
    "tests/service/test_errors.py": 33,
    "tests/service/test_ops.py": 32,
    "tests/test_kernels.py": 30,
    "tests/test_outputs.py": 29,
    "tests/service/test_browser.py": 28,
    "tests/test_ibl_render.py": 27,
    "tests/service/test_cancel_loading.py": 26,
    "tests/service/test_pool.py": 24,
    "tests/test_gltf_variants.py": 23,
    "tests/service/test_batch.py": 23,
    "tests/test_gltf_scene.py": 17,
    "tests/test_visibility.py": 15,
    "tests/test_ibl.py": 13,
    "tests/service/test_visibility_modes.py": 12,
    "tests/service/test_container.py": 12,
    "tests/test_gltf_fuzz.py": 11,
    "tests/test_tiles.py": 10,
    "tests/test_texture_kernels.py": 7,
}
DEFAULT_COST_S = 5.0


def module_cost_s(item: pytest.Item) -> float:
    """The table's cost of the module ``item`` belongs to (its node id's file part)."""
    return MODULE_COST_S.get(item.nodeid.split("::", 1)[0], DEFAULT_COST_S)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # A stable sort: the tests of one module stay together and in their written order.
    items.sort(key=lambda item: -module_cost_s(item))
