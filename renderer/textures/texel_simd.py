"""RGBA texel arithmetic on one 4-lane float32 vector, for the sampling kernels.

A texel of a ``MipPyramid`` is one row of a C-contiguous (T, 4) float32 array: 16 bytes. The
kernels' bilinear lookups read four texels and blend them channel by channel; written as four
scalar expressions, numba emits 16 scalar loads and 12–16 scalar operations per lookup (numba
runs LLVM without its SLP vectorizer, so the four channels are never combined). Here a texel is
loaded as one ``<4 x float>`` and blended on the vector, with the same operations in the same
order per channel (plain IEEE float32 multiply, add, subtract and divide; no fused
multiply-add: LLVM contracts nothing without fast-math flags), so every result is bit for bit
that of the scalar expressions it replaces.

The values are of the numba type :data:`rgba4` (an LLVM ``<4 x float>``): a running sum over
taps stays in one vector register (a 4-tuple would be taken apart and put together again on
every tap, a chain of shuffles the loop waits for). Texel indices are row numbers (any integer
type; not checked against the array's length, as numba does not check indexing either); the
arrays must be C-contiguous with 4 float32 per row (``MipPyramid.texels``, ``out``).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic, models, register_model

_LANES = 4
_F32 = ir.FloatType()
_VEC = ir.VectorType(_F32, _LANES)
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)
_UNDEF = ir.Constant(_VEC, ir.Undefined)


class RGBA4(types.Type):
    """Four float32 channels in one ``<4 x float>`` value."""

    def __init__(self) -> None:
        super().__init__(name="rgba4")


rgba4 = RGBA4()


@register_model(RGBA4)
class _RGBA4Model(models.PrimitiveModel):
    def __init__(self, dmm, fe_type) -> None:  # noqa: ANN001
        super().__init__(dmm, fe_type, _VEC)


def _row(context, builder, array_type, array, row, row_type):  # noqa: ANN001, ANN202
    """Pointer to the ``<4 x float>`` at row ``row`` of a (T, 4) float32 array."""
    data = context.make_array(array_type)(context, builder, array).data
    row = context.cast(builder, row, row_type, types.uint64)
    first = builder.gep(data, [builder.mul(row, ir.Constant(_I64, _LANES))])
    return builder.bitcast(first, _VEC.as_pointer())


def _texel(context, builder, array_type, array, row, row_type):  # noqa: ANN001, ANN202
    return builder.load(_row(context, builder, array_type, array, row, row_type), align=4)


def _splat(builder, value):  # noqa: ANN001, ANN202
    """``<4 x float>`` of one float32 in every lane."""
    vec = builder.insert_element(_UNDEF, value, ir.Constant(_I32, 0))
    return builder.shuffle_vector(vec, _UNDEF, ir.Constant(ir.VectorType(_I32, _LANES), None))


def _lerp(builder, a, b, f):  # noqa: ANN001, ANN202
    """a + (b − a)·f per lane."""
    return builder.fadd(a, builder.fmul(builder.fsub(b, a), f))


def _is_rgba_array(t) -> bool:  # noqa: ANN001
    return (
        isinstance(t, types.Array) and t.dtype == types.float32 and t.ndim == 2 and t.layout == "C"
    )


def _is_index(t) -> bool:  # noqa: ANN001
    return isinstance(t, types.Integer)


@intrinsic
def rgba4_zero(typingctx):  # noqa: ANN001, ANN201, ARG001
    """(0, 0, 0, 0)."""

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return ir.Constant(_VEC, None)

    return rgba4(), codegen


@intrinsic
def rgba4_channels(typingctx, value):  # noqa: ANN001, ANN201, ARG001
    """The four channels as a tuple of float32."""
    if value != rgba4:
        return None
    tuple_type = types.UniTuple(types.float32, _LANES)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        lanes = [builder.extract_element(args[0], ir.Constant(_I32, k)) for k in range(_LANES)]
        return context.make_tuple(builder, tuple_type, lanes)

    return tuple_type(value), codegen


@intrinsic
def rgba4_store(typingctx, out, row, value):  # noqa: ANN001, ANN201, ARG001
    """``out[row, :] = value`` for a (N, 4) float32 array."""
    if not _is_rgba_array(out) or not _is_index(row) or value != rgba4:
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        builder.store(args[2], _row(context, builder, out, args[0], args[1], row), align=4)
        return context.get_dummy_value()

    return types.none(out, row, value), codegen


@intrinsic
def rgba4_lerp(typingctx, lo, hi, f):  # noqa: ANN001, ANN201, ARG001
    """``lo + (hi − lo)·f`` per channel (f float32)."""
    if lo != rgba4 or hi != rgba4 or f != types.float32:
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return _lerp(builder, args[0], args[1], _splat(builder, args[2]))

    return rgba4(lo, hi, f), codegen


@intrinsic
def rgba4_divide(typingctx, value, divisor):  # noqa: ANN001, ANN201, ARG001
    """``value / divisor`` per channel (divisor float32)."""
    if value != rgba4 or divisor != types.float32:
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.fdiv(args[0], _splat(builder, args[1]))

    return rgba4(value, divisor), codegen


@intrinsic
def texel_bilinear(typingctx, texels, a00, a01, a10, a11, fx, fy):  # noqa: ANN001, ANN201, ARG001
    """``lerp(lerp(t00, t01, fx), lerp(t10, t11, fx), fy)`` of texel rows a00 … a11, with
    lerp(a, b, f) = a + (b − a)·f in float32 (fx, fy float32)."""
    rows = (a00, a01, a10, a11)
    if not _is_rgba_array(texels) or not all(map(_is_index, rows)):
        return None
    if fx != types.float32 or fy != types.float32:
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        t00, t01, t10, t11 = (
            _texel(context, builder, texels, args[0], args[1 + k], rows[k]) for k in range(4)
        )
        wx = _splat(builder, args[5])
        top = _lerp(builder, t00, t01, wx)
        bottom = _lerp(builder, t10, t11, wx)
        return _lerp(builder, top, bottom, _splat(builder, args[6]))

    return rgba4(texels, *rows, fx, fy), codegen


@intrinsic
def texel_weighted_sum(typingctx, acc, texels, a00, a01, a10, a11, w00, w01, w10, w11):  # noqa: ANN001, ANN201, ARG001
    """``acc + (w00·t00 + w01·t01 + w10·t10 + w11·t11)`` (summed left to right, float32) of
    texel rows a00 … a11."""
    rows = (a00, a01, a10, a11)
    weights = (w00, w01, w10, w11)
    if acc != rgba4 or not _is_rgba_array(texels) or not all(map(_is_index, rows)):
        return None
    if any(w != types.float32 for w in weights):
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        total = None
        for k in range(4):
            texel = _texel(context, builder, texels, args[1], args[2 + k], rows[k])
            term = builder.fmul(_splat(builder, args[6 + k]), texel)
            total = term if total is None else builder.fadd(total, term)
        return builder.fadd(args[0], total)

    return rgba4(acc, texels, *rows, *weights), codegen
