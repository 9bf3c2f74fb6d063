"""numba's on-disk kernel cache kept in step with the sources it was compiled from.

numba keys a cached kernel by the file of the module that defines it (modification time and
size) and by nothing else. A kernel that inlines functions of other modules — the fused
shading kernel inlines the sampling, lighting, PBR and IBL kernels' helpers and
:mod:`renderer.shading.phong` — keeps its old machine code after one of those changes: after a
``git pull`` it would render with the old code, silently, and the tests would compare stale
kernels. So the first import of the renderer in a process (:mod:`renderer.kernels`) checks
every kernel module here: its fingerprint is a hash of its own source and of every renderer
module it imports at module level, transitively; where the fingerprint differs from the one
saved beside the module's cache (or none was saved), the module's cached kernels are deleted
(numba compiles them again, ``make install`` and a worker's start ahead of any request) and
the new fingerprint is saved.

This reads numba's cache layout (``__pycache__`` beside the module, or ``NUMBA_CACHE_DIR``'s
subfolder per source folder; files ``<module>.<function>-<line>.py<ver>[.<n>].nb[ic]``) without
importing numba: the service's API process imports the renderer for its models and must not
load numba. tests/test_kernel_cache.py checks the layout against numba's own.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
"""The renderer package's folder."""
KERNEL_MARK = "njit("
"""A module whose source names this defines compiled (cached) functions."""
STAMP_SUFFIX = ".kernel-sources"
"""The file beside a module's cache that holds its fingerprint (``<module>.kernel-sources``)."""


def cache_folder(source: Path) -> Path:
    """Where numba caches the functions of the module at ``source``
    (numba.core.caching's in-tree and user-provided locators)."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        return source.parent / "__pycache__"
    folder = str(source.resolve().parent)
    digest = hashlib.sha1(folder.encode()).hexdigest()
    return Path(root).resolve() / f"{os.path.basename(folder)}_{digest}"


def _module_file(name: str, package: Path) -> Path | None:
    """The file of renderer module ``name`` (dotted), or None where it is no module of ours."""
    parts = name.split(".")
    if parts[0] != package.name:
        return None
    base = package.parent.joinpath(*parts)
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


_IMPORT = re.compile(
    r"^(?:from[ \t]+([\w.]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)|import[ \t]+([^\n]*))",
    re.MULTILINE,
)
"""A module-level (unindented) import statement: ``from a.b import (c, d)`` or ``import a.b``."""


def module_imports(source: Path, package: Path = PACKAGE) -> set[Path]:
    """The files of the renderer modules ``source`` imports at module level (``from a.b import
    c`` counts ``a/b/c.py`` where c is a module, else ``a/b``). Imports inside functions and
    ``if`` blocks (TYPE_CHECKING) do not count: they are not compiled into a kernel."""
    found: set[Path] = set()
    for match in _IMPORT.finditer(source.read_text(encoding="utf-8")):
        module, names, plain = match.groups()
        if plain is not None:  # import a.b[ as c], ...
            for words in (name.split() for name in plain.split(",")):
                if words and (f := _module_file(words[0], package)):
                    found.add(f)
            continue
        for words in (n.split() for n in re.sub(r"#[^\n]*", "", names).strip("()").split(",")):
            f = _module_file(f"{module}.{words[0]}", package) if words else None
            if f := f or _module_file(module, package):
                found.add(f)
    found.discard(source)
    found.discard(Path(__file__).resolve())  # renderer.kernels imports this: it compiles nothing
    return found


def fingerprint(
    source: Path, package: Path = PACKAGE, imports: dict[Path, set[Path]] | None = None
) -> str:
    """SHA-256 of ``source`` and of every renderer module it imports, transitively (hex).

    ``imports``: :func:`module_imports` of files already read (filled in), so that one pass
    over many modules reads each file once."""
    imports = {} if imports is None else imports
    seen: set[Path] = set()
    todo = [source]
    while todo:
        path = todo.pop()
        if path not in seen:
            seen.add(path)
            if path not in imports:
                imports[path] = module_imports(path, package)
            todo.extend(imports[path] - seen)
    digest = hashlib.sha256()
    for path in sorted(seen):
        digest.update(str(path.relative_to(package.parent)).encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def kernel_modules(package: Path = PACKAGE) -> list[Path]:
    """The renderer's modules that define compiled functions."""
    return sorted(
        p
        for p in package.rglob("*.py")
        if "__pycache__" not in p.parts
        and p.name != Path(__file__).name
        and KERNEL_MARK in p.read_text(encoding="utf-8")
    )


def drop_stale_kernel_caches(package: Path = PACKAGE) -> list[Path]:
    """Deletes the cached kernels of every kernel module whose fingerprint changed since
    they were saved (or that has none saved) and saves the new ones.

    Returns:
        The files deleted. Folders that cannot be written (a read-only install) are left as
        they are.
    """
    deleted: list[Path] = []
    imports: dict[Path, set[Path]] = {}
    for source in kernel_modules(package):
        folder = cache_folder(source)
        stamp = folder / (source.stem + STAMP_SUFFIX)
        current = fingerprint(source, package, imports)
        try:
            if stamp.read_text() == current:
                continue
        except OSError:
            pass
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with open(folder / (source.stem + ".kernel-lock"), "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # one process of several clears and stamps
                try:
                    if stamp.exists() and stamp.read_text() == current:
                        continue
                    for cached in folder.glob(source.stem + ".*.nb[ic]"):
                        cached.unlink(missing_ok=True)
                        deleted.append(cached)
                    stamp.write_text(current)
                finally:
                    fcntl.flock(lock, fcntl.LOCK_UN)
        except OSError:
            continue
    return deleted
