"""renderer.kernel_cache: numba's cached kernels dropped when a module they inline changes.

The end-to-end case compiles a real cached kernel in a toy package, edits the module whose
function it inlines, and shows numba alone loading the stale kernel, then the check making it
compile the new code."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from renderer import kernel_cache
from renderer.kernel_cache import (
    cache_folder,
    drop_stale_kernel_caches,
    fingerprint,
    kernel_modules,
    module_imports,
)

ROOT = Path(__file__).resolve().parents[1]


def _toy(tmp_path: Path) -> Path:
    """A package ``toy``: a_kernels.f (cached) inlines b.helper; b imports c at module level
    and d inside a function."""
    pkg = tmp_path / "toy"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a_kernels.py").write_text(
        textwrap.dedent(
            """\
            from numba import njit

            from toy.b import helper


            @njit(cache=True)
            def f(x):
                return helper(x)
            """
        )
    )
    (pkg / "b.py").write_text(
        textwrap.dedent(
            """\
            from numba import njit

            from toy import c  # noqa: F401
            from toy.c import (
                SCALE,  # a comment inside the parentheses
            )


            @njit(inline="always")
            def helper(x):
                return x + 1.0


            def later():
                from toy.d import NOTHING  # noqa: F401
            """
        )
    )
    (pkg / "c.py").write_text("SCALE = 1.0\n")
    (pkg / "d.py").write_text("NOTHING = None\n")
    return pkg


def test_module_imports_are_the_module_level_ones(tmp_path: Path) -> None:
    pkg = _toy(tmp_path)
    assert module_imports(pkg / "a_kernels.py", pkg) == {pkg / "b.py"}
    assert module_imports(pkg / "b.py", pkg) == {pkg / "c.py"}  # d's import is in a function
    assert kernel_modules(pkg) == [pkg / "a_kernels.py", pkg / "b.py"]


def test_fingerprint_follows_transitive_imports_only(tmp_path: Path) -> None:
    pkg = _toy(tmp_path)
    first = fingerprint(pkg / "a_kernels.py", pkg)
    (pkg / "d.py").write_text("NOTHING = 1\n")  # imported inside a function only
    assert fingerprint(pkg / "a_kernels.py", pkg) == first
    (pkg / "c.py").write_text("SCALE = 2.0\n")  # two imports away
    assert fingerprint(pkg / "a_kernels.py", pkg) != first


def test_stale_caches_are_deleted_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = _toy(tmp_path)
    cache = pkg / "__pycache__"
    cache.mkdir()
    names = ["a_kernels.f-7.py311.nbi", "a_kernels.f-7.py311.1.nbc", "b.helper-9.py311.nbi"]
    other = cache / "c.cpython-311.pyc"
    for name in [*names, other.name]:
        (cache / name).write_bytes(b"x")
    # No fingerprint saved yet: the caches may be from any sources, so they go.
    assert sorted(p.name for p in drop_stale_kernel_caches(pkg)) == sorted(names)
    assert other.exists()
    saved = (cache / "a_kernels.kernel-sources").read_text()
    assert saved == fingerprint(pkg / "a_kernels.py", pkg)
    for name in names:
        (cache / name).write_bytes(b"x")
    assert drop_stale_kernel_caches(pkg) == []  # unchanged sources keep them
    (pkg / "c.py").write_text("SCALE = 3.0\n")  # both modules import c
    assert sorted(p.name for p in drop_stale_kernel_caches(pkg)) == sorted(names)


def test_cache_folder_is_numbas(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from numba.core.caching import _CacheLocator

    from renderer.shading import fused_kernels

    source = Path(fused_kernels.__file__)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    path = fused_kernels.shade_kernel._cache._cache_path
    assert cache_folder(source) == Path(path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert cache_folder(source) == tmp_path / _CacheLocator.get_suitable_cache_subpath(str(source))
    assert kernel_cache.PACKAGE / "shading" / "fused_kernels.py" in kernel_modules()


def test_an_edited_inlined_helper_is_compiled_again(tmp_path: Path) -> None:
    pkg = _toy(tmp_path)
    run = textwrap.dedent(
        f"""\
        import sys
        from pathlib import Path
        sys.path.insert(0, {str(tmp_path)!r})
        from renderer.kernel_cache import drop_stale_kernel_caches
        if sys.argv[1] == "check":
            drop_stale_kernel_caches(Path({str(pkg)!r}))
        from toy.a_kernels import f
        print(f(1.0))
        """
    )

    def f_of_one(mode: str) -> str:
        env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "PYTHONDONTWRITEBYTECODE": "1"}
        proc = subprocess.run(
            [sys.executable, "-c", run, mode], capture_output=True, text=True, env=env, check=True
        )
        return proc.stdout.strip()

    assert f_of_one("check") == "2.0"  # compiled and cached: helper adds 1
    b = pkg / "b.py"
    # Another size as well as other bytes: Python's own .pyc check compares the source's
    # whole-second mtime and size, so a same-size edit in the same second would import the
    # old bytecode (and no .pyc is written anyway). a_kernels.py stays untouched.
    b.write_text(b.read_text().replace("x + 1.0", "x + 2.000"))
    assert f_of_one("numba alone") == "2.0"  # numba loads the stale kernel
    assert f_of_one("check") == "3.0"  # the check dropped it: the new helper
