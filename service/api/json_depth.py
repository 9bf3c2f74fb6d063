"""Nesting depth of JSON text, measured before it is parsed (``RENDER_MAX_JSON_DEPTH``).

A document nested hundreds deep parses, but every recursive step after it (pickling the task
for a worker, validation, the loader) can hit Python's recursion limit: the depth is bounded
where the text comes in, for every request form (the JSON body, a multipart ``settings`` part,
an uploaded ``.gltf``/``.json`` scene, the JSON chunk of a GLB, raw or base64 in
``{"glb": …}``).

The measure: strings removed (one regular expression), every byte but ``[]{}`` deleted
(``bytes.translate``), the running sum of +1/−1 taken with numpy in chunks. Linear, about
0.1 s for 64 MB, and it never recurses.
"""

from __future__ import annotations

import base64
import binascii
import re
import struct

import numpy as np

_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_OPEN = np.zeros(256, np.int8)
_OPEN[list(b"[{")] = 1
_OPEN[list(b"]}")] = -1
_CHUNK = 1 << 22


def json_depth(text: bytes | str) -> int:
    """The deepest nesting of arrays and objects in ``text`` (0 for a scalar).

    Invalid JSON gives some number (the parser refuses it afterwards); valid JSON its depth.
    """
    if isinstance(text, str):
        text = text.encode("utf-8", "surrogatepass")
    brackets = _STRING.sub(b"", text).translate(None, _NOT_BRACKETS)
    deepest, level = 0, 0
    for start in range(0, len(brackets), _CHUNK):
        steps = _OPEN[np.frombuffer(brackets, np.uint8, min(_CHUNK, len(brackets) - start), start)]
        running = np.cumsum(steps, dtype=np.int64) + level
        deepest = max(deepest, int(running.max()))
        level = int(running[-1])
    return deepest


def glb_json_chunk(data: bytes) -> bytes | None:
    """The JSON chunk of a GLB (None when ``data`` is not one; the loader says why)."""
    if len(data) < 20 or data[:4] != b"glTF":
        return None
    (length,) = struct.unpack_from("<I", data, 12)
    return data[20 : 20 + length]


def base64_glb_json_chunk(text: str) -> bytes | None:
    """The JSON chunk of a base64 GLB, decoding only the bytes up to its end."""
    try:
        head = base64.b64decode(text[:28], validate=False)
        if len(head) < 20 or head[:4] != b"glTF":
            return None
        (length,) = struct.unpack_from("<I", head, 12)
        end = -(-(20 + length) // 3) * 4  # base64 characters covering bytes [0, 20 + length)
        return glb_json_chunk(base64.b64decode(text[:end], validate=False))
    except (binascii.Error, ValueError):
        return None
