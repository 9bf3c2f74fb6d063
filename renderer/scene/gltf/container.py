"""glTF containers: GLB files, JSON text, and the bytes behind buffers and images.

Nothing here opens a file or a socket: a URI is either a ``data:`` URI or the exact
(percent-decoded) name of a file the caller supplied in ``assets``.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from urllib.parse import unquote

from renderer.errors import SceneError
from renderer.scene.gltf._json import child, get_int, get_str

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942


@dataclass
class Container:
    """A parsed glTF file: its JSON document and, for a GLB, the BIN chunk's bytes."""

    document: dict
    binary_chunk: bytes | None = None


def parse_container(document: dict | bytes | bytearray | memoryview) -> Container:
    """Parses a glTF JSON dict, a ``.gltf`` JSON text or a ``.glb`` (sniffed by its magic).

    Raises:
        SceneError: a malformed GLB (loc ``/glb/...``) or invalid JSON (loc ``/``).
    """
    if isinstance(document, dict):
        return Container(document)
    data = bytes(document)
    if data[:4] == GLB_MAGIC:
        return parse_glb(data)
    if not data.removeprefix(b"\xef\xbb\xbf").lstrip(b" \t\r\n").startswith(b"{"):
        raise SceneError(
            "/",
            f"neither a GLB file (it starts with {data[:4]!r}, not the magic {GLB_MAGIC!r})"
            " nor glTF JSON text (which starts with '{')",
        )
    return Container(parse_json_text(data, "/"))


def parse_json_text(data: bytes, loc: str) -> dict:
    """A JSON object from UTF-8 text (a byte-order mark is allowed)."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SceneError(
            loc, f"the glTF JSON is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(
            loc, f"invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    except RecursionError:
        raise SceneError(loc, "invalid JSON: nested too deeply") from None
    if not isinstance(value, dict):
        raise SceneError(loc, "the glTF JSON must be an object")
    return value


def parse_glb(data: bytes) -> Container:
    """Splits a GLB into its JSON document and BIN chunk (glTF 2.0 §4.4).

    Layout: a 12-byte header (magic ``glTF``, uint32 version 2, uint32 total length), then
    chunks of (uint32 length, uint32 type, data); the first chunk is JSON, an optional second
    one BIN; chunks of other types are skipped.
    """
    if len(data) < 12:
        raise SceneError("/glb/header", f"truncated GLB: {len(data)} bytes, the header needs 12")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC:
        raise SceneError("/glb/header/magic", f"not a GLB file (magic {magic!r})")
    if version != 2:
        raise SceneError("/glb/header/version", f"GLB version {version} is not supported (2)")
    if length > len(data):
        raise SceneError(
            "/glb/header/length",
            f"truncated GLB: the header says {length} bytes, the file has {len(data)}",
        )
    if length < 20:
        raise SceneError("/glb/header/length", f"GLB length {length} leaves no room for a chunk")
    offset = 12
    json_chunk: bytes | None = None
    bin_chunk: bytes | None = None
    index = 0
    while offset < length:
        loc = f"/glb/chunks/{index}"
        if offset + 8 > length:
            raise SceneError(loc, "truncated chunk header")
        chunk_length, chunk_type = struct.unpack_from("<II", data, offset)
        start = offset + 8
        if start + chunk_length > length:
            raise SceneError(
                child(loc, "chunkLength"),
                f"chunk of {chunk_length} bytes at byte {start} runs past the end ({length})",
            )
        chunk = data[start : start + chunk_length]
        if index == 0:
            if chunk_type != CHUNK_JSON:
                raise SceneError(child(loc, "chunkType"), "the first chunk must be JSON")
            json_chunk = chunk
        elif chunk_type == CHUNK_BIN and bin_chunk is None:
            if index != 1:
                raise SceneError(child(loc, "chunkType"), "the BIN chunk must be the second")
            bin_chunk = chunk
        elif chunk_type == CHUNK_JSON:
            raise SceneError(child(loc, "chunkType"), "a GLB has only one JSON chunk")
        # Chunks are 4-byte aligned; a writer that forgot the padding is tolerated.
        offset = start + chunk_length
        offset += (-offset) % 4 if offset + (-offset) % 4 <= length else 0
        index += 1
    if json_chunk is None:
        raise SceneError("/glb/chunks/0", "the GLB has no JSON chunk")
    return Container(parse_json_text(json_chunk.rstrip(b" \x00"), "/glb/chunks/0"), bin_chunk)


def decode_data_uri(uri: str, loc: str) -> tuple[bytes, str | None]:
    """The bytes and media type of a ``data:[<type>][;base64],<data>`` URI (RFC 2397)."""
    header, sep, payload = uri[5:].partition(",")
    if not sep:
        raise SceneError(loc, "malformed data: URI (no comma)")
    params = header.split(";")
    media_type = params[0].strip().lower() or None
    if params[-1].strip().lower() == "base64":
        compact = "".join(unquote(payload).split())
        compact += "=" * (-len(compact) % 4)  # some writers drop the padding
        try:
            return base64.b64decode(compact, validate=True), media_type
        except (binascii.Error, ValueError) as exc:
            raise SceneError(loc, f"invalid base64 in data: URI ({exc})") from None
    return unquote(payload, encoding="latin-1").encode("latin-1"), media_type


def resolve_uri(uri: str, loc: str, assets: Mapping[str, bytes]) -> tuple[bytes, str | None]:
    """The bytes a URI names: a ``data:`` URI, or a supplied asset named exactly like the URI.

    Raises:
        SceneError: any other URI (schemes, absolute paths, ``..``, unsupplied names).
    """
    if uri[:5].lower() == "data:":
        return decode_data_uri(uri, loc)
    name = unquote(uri)
    scheme = name.split(":", 1)[0] if ":" in name else ""
    if scheme and "/" not in scheme and "\\" not in scheme:
        raise SceneError(
            loc, f"URI scheme {scheme + ':'!r} is not allowed: only data: URIs and uploaded assets"
        )
    segments = name.replace("\\", "/").split("/")
    if name.startswith(("/", "\\")) or ".." in segments or "\x00" in name:
        raise SceneError(loc, f"URI {uri!r} escapes the upload: only names of uploaded assets")
    if name in assets:
        return bytes(assets[name]), None
    plain = "/".join(segment for segment in segments if segment != ".")  # "./a.png" is "a.png"
    if plain in assets:
        return bytes(assets[plain]), None
    supplied = ", ".join(sorted(assets)[:10]) or "none"
    raise SceneError(loc, f"asset {name!r} was not supplied (uploaded assets: {supplied})")


def check_assets(document: dict, assets: Mapping[str, bytes]) -> None:
    """Every relative URI of ``buffers`` and ``images`` names a supplied asset.

    Raises:
        SceneError: one error naming every missing asset (``/buffers/0/uri``,
            ``/images/2/uri``, ...), so that one retry can send them all.
    """
    missing: list[dict] = []
    for kind in ("buffers", "images"):
        items = document.get(kind)
        if not isinstance(items, list):
            continue
        for index, item in enumerate(items):
            uri = item.get("uri") if isinstance(item, dict) else None
            if not isinstance(uri, str) or uri[:5].lower() == "data:":
                continue
            name = unquote(uri)
            if ":" in name.split("/", 1)[0] or name.startswith(("/", "\\")) or ".." in name:
                continue  # not a plain name: resolve_uri refuses it, naming why
            plain = "/".join(s for s in name.replace("\\", "/").split("/") if s != ".")
            if name not in assets and plain not in assets:
                missing.append({"loc": f"/{kind}/{index}/uri", "msg": f"{name!r} not supplied"})
    if missing:
        supplied = ", ".join(sorted(assets)[:10]) or "none"
        first = missing[0]
        raise SceneError(
            first["loc"],
            f"{first['msg']} ({len(missing)} missing asset(s); uploaded assets: {supplied})",
            more=missing[1:],
        )


class BufferSource:
    """The bytes of each buffer, loaded on first use and checked against ``byteLength``."""

    def __init__(self, buffers: list[dict], container: Container, assets: Mapping[str, bytes]):
        self._buffers = buffers
        self._container = container
        self._assets = assets
        self._cache: dict[int, bytes] = {}

    def __len__(self) -> int:
        return len(self._buffers)

    def get(self, index: int) -> bytes:
        """Buffer ``index``'s bytes, exactly ``byteLength`` of them."""
        if index in self._cache:
            return self._cache[index]
        loc = f"/buffers/{index}"
        buffer = self._buffers[index]
        byte_length = get_int(buffer, "byteLength", loc, minimum=1)
        if "uri" in buffer:
            data, _ = resolve_uri(get_str(buffer, "uri", loc), child(loc, "uri"), self._assets)
        elif index == 0 and self._container.binary_chunk is not None:
            data = self._container.binary_chunk
        else:
            raise SceneError(
                child(loc, "uri"), "the buffer has no uri and there is no GLB BIN chunk"
            )
        if len(data) < byte_length:
            raise SceneError(
                child(loc, "byteLength"),
                f"byteLength {byte_length} but the data has only {len(data)} bytes",
            )
        data = data[:byte_length]
        self._cache[index] = data
        return data
