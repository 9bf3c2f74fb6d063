"""Every ``sh`` block of README.md and docs/*.md runs as written, from a fresh copy of the
repository (its tracked files only: the samples the examples need must ship), against a real
service on a free port (``U=http://127.0.0.1:8000`` is the one substitution). A block marked
```` ```sh no-test ```` (a server that never returns, a container) is left out; nothing else.

Each file an example saves with ``-o`` must be what its name says (PNG, EXR, multipart), never
an error document saved as an image."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from renderer.kernel_cache import STAMP_SUFFIX
from tests.service.conftest import ServiceProcess

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```\s*$", re.M | re.S)
MAGIC = {
    ".png": b"\x89PNG\r\n\x1a\n",
    ".exr": b"\x76\x2f\x31\x01",
    ".multipart": b"--",
    ".zip": b"PK\x03\x04",
}


def blocks() -> list[tuple[str, str]]:
    """(where, text) of every distinct runnable sh block, in document order."""
    out, seen = [], set()
    for path in DOCS:
        text = path.read_text()
        for match in FENCE.finditer(text):
            info = match.group(1).split()
            if info[:1] != ["sh"] or "no-test" in info or match.group(2) in seen:
                continue
            seen.add(match.group(2))
            line = text[: match.start()].count("\n") + 1
            out.append((f"{path.relative_to(ROOT)}:{line}", match.group(2)))
    return out


def test_there_are_examples_and_the_convention_is_kept():
    found = blocks()
    assert len(found) >= 2, found
    for path in DOCS:
        for info in re.findall(r"^```(\S*)", path.read_text(), re.M):
            assert info in ("", "sh", "json", "python", "text"), (path, info)
    for where, text in found:
        for command in re.split(r"(?<!\\)\n", text):  # each logical line
            if "curl" in command and re.search(r"-o \S+\.(png|exr)", command):
                assert "--fail" in command, (where, command)


def test_no_file_cites_a_document_the_clone_lacks():
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    this = "tests/service/test_doc_examples.py"
    for name in tracked:
        if name.endswith((".py", ".md", ".html")) and name != this and (ROOT / name).is_file():
            assert "API.md" not in (ROOT / name).read_text(), name


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    """The repository's tracked (and new, not ignored) files, as a fresh clone has them after
    `make install` (which compiles the kernels)."""
    target = tmp_path_factory.mktemp("clone")
    names = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for raw in names:
        if not raw:
            continue
        source = ROOT / raw.decode()
        if source.is_file():
            (target / raw.decode()).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target / raw.decode())
    # what `make install` adds to a clone: numba's compiled kernels (same sources, same stamps)
    # and the fingerprints of their sources (renderer/kernel_cache.py: without them the first
    # import would drop every cached kernel as of unknown sources)
    for pattern in ("__pycache__/*.nb[ic]", f"__pycache__/*{STAMP_SUFFIX}"):
        for cached in (ROOT / "renderer").rglob(pattern):
            destination = target / cached.relative_to(ROOT)
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(cached, destination)
    return target


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    svc = ServiceProcess(tmp_path_factory.mktemp("examples") / "data", workers=2).start()
    yield svc
    svc.stop()


@pytest.mark.parametrize(("where", "text"), blocks(), ids=[w for w, _ in blocks()])
def test_example_runs_as_written(clone, served, where, text):
    script = text.replace("U=http://127.0.0.1:8000", f"U={served.url}")
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "PYTHONPATH": str(clone),
    }
    done = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", script],
        cwd=clone,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, f"{where}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    for name in re.findall(r"-o (\S+)", script) + re.findall(r"--depth (\S+)", script):
        path = clone / name
        # a file, or the directory of a CLI batch (-o DIR: DIR/frames/NNNN/<output>)
        files = sorted((path / "frames").glob("*/*")) if path.is_dir() else [path]
        assert files and all(f.is_file() for f in files), (where, name)
        for file in files:
            magic = MAGIC.get(file.suffix)
            if magic:
                assert file.read_bytes().startswith(magic), (where, name, file.read_bytes()[:200])


def test_bench_scenes_runs_from_any_directory(clone, tmp_path):
    """`python bench/scenes.py` with no argument writes beside itself, wherever it is run."""
    done = subprocess.run(
        [sys.executable, str(clone / "bench" / "scenes.py")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert (clone / "bench" / "scenes" / "small_scene.glb").stat().st_size > 1000
    assert not (tmp_path / "bench").exists()
