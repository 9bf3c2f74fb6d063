"""The suite's collection order (tests/conftest.py): heaviest modules first, for xdist's
loadfile scheduler."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from tests.conftest import MODULE_COST_S, pytest_collection_modifyitems

ROOT = Path(__file__).resolve().parents[1]


def test_every_costed_module_exists():
    missing = [name for name in MODULE_COST_S if not (ROOT / name).is_file()]
    assert missing == []


def test_modules_sort_heaviest_first_and_keep_their_tests_together_in_order():
    nodeids = [
        "tests/test_a_unlisted.py::test_1",
        "tests/test_a_unlisted.py::test_2",
        "tests/test_memory.py::test_1",
        "tests/test_memory.py::test_2",
        "tests/service/test_jobs.py::test_1",
        "tests/test_z_unlisted.py::test_1",
    ]
    items = [SimpleNamespace(nodeid=nodeid) for nodeid in nodeids]
    pytest_collection_modifyitems(items)
    assert [item.nodeid for item in items] == [
        "tests/service/test_jobs.py::test_1",  # 199 s
        "tests/test_memory.py::test_1",  # 71 s
        "tests/test_memory.py::test_2",
        "tests/test_a_unlisted.py::test_1",  # unlisted: the default cost, written order
        "tests/test_a_unlisted.py::test_2",
        "tests/test_z_unlisted.py::test_1",
    ]
