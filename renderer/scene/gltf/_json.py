"""Typed access to glTF JSON values, each failure a :class:`SceneError` naming its glTF path.

Every getter takes the object, the key and the object's own path (``/materials/2``); the error
names ``<path>/<key>``. Booleans are never accepted as numbers.
"""

from __future__ import annotations

import math
from typing import Any

from renderer.errors import SceneError

_MISSING = object()


def child(loc: str, key: str | int) -> str:
    """The glTF path of ``key`` inside the object at ``loc`` (``"" + "meshes"`` → ``/meshes``)."""
    return f"{loc}/{key}"


def get_object(obj: dict, key: str, loc: str, *, required: bool = False) -> dict | None:
    """``obj[key]`` as a JSON object, or None when absent (an error when ``required``)."""
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if required:
            raise SceneError(child(loc, key), "is required")
        return None
    if not isinstance(value, dict):
        raise SceneError(child(loc, key), f"must be an object, not {_kind(value)}")
    return value


def get_array(obj: dict, key: str, loc: str, *, required: bool = False) -> list:
    """``obj[key]`` as a JSON array ([] when absent, an error when ``required``)."""
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if required:
            raise SceneError(child(loc, key), "is required")
        return []
    if not isinstance(value, list):
        raise SceneError(child(loc, key), f"must be an array, not {_kind(value)}")
    return value


def get_objects(obj: dict, key: str, loc: str) -> list[dict]:
    """``obj[key]`` as an array of objects ([] when absent)."""
    items = get_array(obj, key, loc)
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise SceneError(child(child(loc, key), i), f"must be an object, not {_kind(item)}")
    return items


def get_int(
    obj: dict,
    key: str,
    loc: str,
    default: Any = _MISSING,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
) -> Any:
    """``obj[key]`` as an integer in [minimum, maximum]; ``default`` when absent (else required).

    JSON numbers like ``3.0`` are accepted as 3.
    """
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if default is _MISSING:
            raise SceneError(child(loc, key), "is required")
        return default
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise SceneError(child(loc, key), f"must be an integer, not {_kind(value)}")
    if minimum is not None and value < minimum:
        raise SceneError(child(loc, key), f"{value} is below the minimum {minimum}")
    if maximum is not None and value > maximum:
        raise SceneError(child(loc, key), f"{value} is above the maximum {maximum}")
    return value


def get_index(obj: dict, key: str, loc: str, size: int, target: str, *, required: bool = False):
    """``obj[key]`` as an index into the top-level array ``target`` of ``size`` items, or None."""
    if key not in obj:
        if required:
            raise SceneError(child(loc, key), "is required")
        return None
    value = get_int(obj, key, loc, minimum=0)
    if value >= size:
        raise SceneError(
            child(loc, key), f"refers to {target} {value}, but the file has {size} {target}"
        )
    return value


def get_number(
    obj: dict,
    key: str,
    loc: str,
    default: Any = _MISSING,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: float | None = None,
) -> Any:
    """``obj[key]`` as a finite float within the bounds; ``default`` when absent (else required)."""
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if default is _MISSING:
            raise SceneError(child(loc, key), "is required")
        return default
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(child(loc, key), f"must be a number, not {_kind(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(child(loc, key), "must be finite")
    if minimum is not None and value < minimum:
        raise SceneError(child(loc, key), f"{value} is below the minimum {minimum}")
    if maximum is not None and value > maximum:
        raise SceneError(child(loc, key), f"{value} is above the maximum {maximum}")
    if exclusive_minimum is not None and value <= exclusive_minimum:
        raise SceneError(child(loc, key), f"{value} must be greater than {exclusive_minimum}")
    return value


def get_numbers(
    obj: dict,
    key: str,
    loc: str,
    length: int,
    default: Any = _MISSING,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
) -> Any:
    """``obj[key]`` as a list of ``length`` finite floats; ``default`` when absent."""
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if default is _MISSING:
            raise SceneError(child(loc, key), "is required")
        return default
    return as_numbers(value, child(loc, key), length, minimum=minimum, maximum=maximum)


def as_numbers(
    value: Any, loc: str, length: int, *, minimum: float | None = None, maximum: float | None = None
) -> list[float]:
    """``value`` (at path ``loc``) as a list of ``length`` finite floats within the bounds."""
    if not isinstance(value, list) or len(value) != length:
        raise SceneError(loc, f"must be an array of {length} numbers")
    items = dict(enumerate(value))
    return [get_number(items, i, loc, minimum=minimum, maximum=maximum) for i in range(length)]


def get_str(obj: dict, key: str, loc: str, default: Any = _MISSING) -> Any:
    """``obj[key]`` as a string; ``default`` when absent (else required)."""
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if default is _MISSING:
            raise SceneError(child(loc, key), "is required")
        return default
    if not isinstance(value, str):
        raise SceneError(child(loc, key), f"must be a string, not {_kind(value)}")
    return value


def get_bool(obj: dict, key: str, loc: str, default: bool) -> bool:
    """``obj[key]`` as a boolean; ``default`` when absent."""
    value = obj.get(key, default)
    if not isinstance(value, bool):
        raise SceneError(child(loc, key), f"must be true or false, not {_kind(value)}")
    return value


def get_enum(obj: dict, key: str, loc: str, allowed: dict, default: Any = _MISSING) -> Any:
    """``allowed[obj[key]]``: a value from a closed set (ints or strings), mapped."""
    value = obj.get(key, _MISSING)
    if value is _MISSING:
        if default is _MISSING:
            raise SceneError(child(loc, key), "is required")
        return default
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int | str) or value not in allowed:
        names = ", ".join(str(k) for k in allowed)
        raise SceneError(child(loc, key), f"{value!r} is not one of {names}")
    return allowed[value]


def _kind(value: Any) -> str:
    return {
        dict: "an object",
        list: "an array",
        str: "a string",
        bool: "a boolean",
        int: "a number",
        float: "a number",
        type(None): "null",
    }.get(type(value), type(value).__name__)
