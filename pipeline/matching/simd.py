"""Explicit SIMD steps for the matchers' numba kernels: LLVM vector code for 16 levels at a
time, written as numba intrinsics (docs/architecture.md, ``pipeline/matching/``).

numba leaves vectorisation to LLVM. A loop over a band's 16 levels with a run-time count
is vectorised behind run-time checks that its arrays do not overlap, and those checks,
with the loop's set-up, run again at every pixel; a loop of a constant 16 levels is
unrolled before it is vectorised and, its arrays possibly overlapping, stays scalar. On
MGM's aggregation (one direction over a tile of 160 x 2048 pixels, one thread, 16
levels) such loops took 14.8 ms; with these steps, and two lines of path costs in place
of the tile's volume, 3.4 ms. Each step loads its 16 levels as one
vector, computes and stores them: the caller guarantees that what it reads and what it
writes do not overlap.
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

LANES = 16
"""Levels a step takes: 16 uint16 path costs, one AVX2 register."""
_I8, _I16, _I32 = ir.IntType(8), ir.IntType(16), ir.IntType(32)
_V8, _V16, _V32 = (ir.VectorType(t, LANES) for t in (_I8, _I16, _I32))


def _address(context, builder, array_type, array, offset, vector: ir.VectorType):
    """A pointer to array[offset ..] as a ``vector``."""
    data = context.make_array(array_type)(context, builder, array).data
    return builder.bitcast(builder.gep(data, [offset]), vector.as_pointer())


def _load(context, builder, array_type, array, offset, vector: ir.VectorType):
    """The elements array[offset ..] as one ``vector`` (unaligned)."""
    return builder.load(_address(context, builder, array_type, array, offset, vector), align=1)


def _store(context, builder, array_type, array, offset, value) -> None:
    """Store the vector ``value`` at array[offset ..] (unaligned)."""
    builder.store(value, _address(context, builder, array_type, array, offset, value.type), align=1)


def _lanes(value: int, vector: ir.VectorType) -> ir.Constant:
    """A constant vector holding ``value`` in every lane."""
    return ir.Constant(vector, [value] * vector.count)


def _counted(builder, start):
    """The uint32 lanes start, start + 1, .., start + 15 (``start`` a 64-bit integer)."""
    first = _splat(builder, builder.trunc(start, _I32), _V32)
    return builder.add(first, ir.Constant(_V32, list(range(LANES))))


def _splat(builder, scalar, vector: ir.VectorType):
    """A vector holding ``scalar`` in every lane."""
    undefined = ir.Constant(vector, ir.Undefined)
    first = builder.insert_element(undefined, scalar, ir.Constant(_I32, 0))
    zeros = ir.Constant(ir.VectorType(_I32, vector.count), [0] * vector.count)
    return builder.shuffle_vector(first, undefined, zeros)


def _min(builder, a, b):
    """Lane-wise unsigned minimum."""
    return builder.select(builder.icmp_unsigned("<", a, b), a, b)


def _least(builder, vector):
    """The unsigned minimum over a vector's lanes."""
    width = vector.type.element
    name = f"llvm.vector.reduce.umin.v{vector.type.count}i{width.width}"
    function = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(width, [vector.type]), name
    )
    return builder.call(function, [vector])


@intrinsic
def path_step(typingctx, cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2):
    """MGM's path cost for 16 levels of a pixel from two predecessors; returns their least.

    cost[c ..] (uint8): the pixel's census costs at the 16 levels; one[o1 ..] and
    two[o2 ..] (uint16): each predecessor's path costs from the level below the first to
    the level above the last (18 values); m1, m2: the predecessors' least path costs;
    p1, p2: the penalties. Per level, with t = min(L(d), m + p2, min(L(d - 1), L(d + 1)) +
    p1) for each predecessor: v = 2 cost + (t1 - m1 + t2 - m2) / 2 (integer halving),
    written to out[at ..] and added to total[c ..] (uint16). ``out`` must not overlap the
    predecessors' values.
    """
    signature = types.uint16(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2)

    def codegen(context, builder, sig, args):
        ta = sig.args
        costs = builder.zext(_load(context, builder, ta[0], args[0], args[1], _V8), _V16)
        pen1, pen2 = (_splat(builder, value, _V16) for value in args[11:13])
        terms = []
        for array, offset, least, t in ((4, 5, 9, ta[4]), (6, 7, 10, ta[6])):
            levels = [
                _load(
                    context,
                    builder,
                    t,
                    args[array],
                    builder.add(args[offset], ir.Constant(args[offset].type, step)),
                    _V16,
                )
                for step in range(3)
            ]
            low = _splat(builder, args[least], _V16)
            beside = builder.add(_min(builder, levels[0], levels[2]), pen1)
            best = _min(builder, _min(builder, levels[1], builder.add(low, pen2)), beside)
            terms.append(builder.sub(best, low))
        half = builder.lshr(builder.add(*terms), _lanes(1, _V16))
        value = builder.add(builder.shl(costs, _lanes(1, _V16)), half)
        _store(context, builder, ta[2], args[2], args[3], value)
        summed = _load(context, builder, ta[8], args[8], args[1], _V16)
        _store(context, builder, ta[8], args[8], args[1], builder.add(summed, value))
        return _least(builder, value)

    return signature, codegen


@intrinsic
def census_step(typingctx, codes, at, code, ok, half, out, o):
    """Census costs at 16 levels: out[o ..] (uint8) = the number of bits in which ``code``
    and codes[at ..] (uint32) differ, ``half`` where ok[at ..] (bool) is false."""
    signature = types.none(codes, at, code, ok, half, out, o)

    def codegen(context, builder, sig, args):
        ta = sig.args
        right = _load(context, builder, ta[0], args[0], args[1], _V32)
        differ = builder.xor(right, _splat(builder, args[2], _V32))
        count = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_V32, [_V32]), "llvm.ctpop.v16i32"
        )
        bits = builder.trunc(builder.call(count, [differ]), _V8)
        valid = _load(context, builder, ta[3], args[3], args[1], _V8)
        inside = builder.icmp_unsigned("!=", valid, _lanes(0, _V8))
        value = builder.select(inside, bits, _splat(builder, args[4], _V8))
        _store(context, builder, ta[5], args[5], args[6], value)
        return context.get_dummy_value()

    return signature, codegen


@intrinsic
def winner_step(typingctx, total, t, index, level, keys, k):
    """The least of 16 levels' summed costs (total[t ..], uint16) as a uint32 key: the cost
    above, the level's index in its band below (``index`` .. ``index`` + 15), so that the
    least key is the lowest level of least cost. The same levels' right-pixel keys, the
    cost above and 0xFFFF - the level below (``level`` .. ``level`` + 15; the least is the
    highest level, so the leftmost left pixel), lower keys[k ..] (uint32) where less."""
    signature = types.uint32(total, t, index, level, keys, k)

    def codegen(context, builder, sig, args):
        ta = sig.args
        summed = builder.zext(_load(context, builder, ta[0], args[0], args[1], _V16), _V32)
        above = builder.shl(summed, _lanes(16, _V32))
        own = builder.or_(above, _counted(builder, args[2]))
        right = builder.or_(above, builder.sub(_lanes(0xFFFF, _V32), _counted(builder, args[3])))
        old = _load(context, builder, ta[4], args[4], args[5], _V32)
        _store(context, builder, ta[4], args[4], args[5], _min(builder, old, right))
        return _least(builder, own)

    return signature, codegen


@intrinsic
def least_apart(typingctx, total, t, index, top):
    """The least of 16 levels' summed costs (total[t ..], uint16; the levels ``index`` ..
    ``index`` + 15 of a band) among those more than one level from ``top``; 0xFFFF where
    none is."""
    signature = types.uint16(total, t, index, top)

    def codegen(context, builder, sig, args):
        summed = _load(context, builder, sig.args[0], args[0], args[1], _V16)
        apart = builder.sub(
            _counted(builder, args[2]), _splat(builder, builder.trunc(args[3], _I32), _V32)
        )
        near = builder.icmp_unsigned("<", builder.add(apart, _lanes(1, _V32)), _lanes(3, _V32))
        kept = builder.select(near, _lanes(0xFFFF, _V16), summed)
        return _least(builder, kept)

    return signature, codegen
