"""A zip of files written as it streams: no temporary file, memory bounded by one chunk.

``zipfile`` writes to a sink that cannot seek by putting each entry's sizes and CRC in a data
descriptor after its bytes (APPNOTE 4.3.9), so the archive is produced front to back and
handed out in pieces as they are made. Entries are stored, not deflated: PNG and EXR are
compressed already.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterable, Iterator
from pathlib import Path

CHUNK_BYTES = 1 << 20


class _Sink:
    """A write-only, unseekable file whose bytes are taken out by :meth:`take`."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._written = 0

    def write(self, data: bytes) -> int:
        self._parts.append(bytes(data))
        self._written += len(data)
        return len(data)

    def tell(self) -> int:  # zipfile asks for offsets; it never seeks an unseekable file
        return self._written

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        data = b"".join(self._parts)
        self._parts.clear()
        return data


def zip_stream(
    files: Iterable[tuple[str, Path]], chunk_bytes: int = CHUNK_BYTES
) -> Iterator[bytes]:
    """The bytes of a zip holding each ``(name in the archive, path)``, in pieces of about
    ``chunk_bytes``."""
    sink = _Sink()
    with zipfile.ZipFile(sink, "w", compression=zipfile.ZIP_STORED) as archive:  # type: ignore[arg-type]
        for name, path in files:
            with path.open("rb") as source, archive.open(name, "w", force_zip64=True) as entry:
                while block := source.read(chunk_bytes):
                    entry.write(block)
                    yield sink.take()
            yield sink.take()
    yield sink.take()
