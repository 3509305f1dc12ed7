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

import numpy as np
from llvmlite import binding, ir
from numba.core import cgutils, config, types
from numba.extending import intrinsic

LANES = 16
"""Levels a step takes: 16 uint16 path costs, one AVX2 register."""
BIG = np.uint16(30000)
"""MGM's path cost of the levels beyond a band (never chosen; path costs stay below 100)."""
_I8, _I16, _I32 = ir.IntType(8), ir.IntType(16), ir.IntType(32)
_V8, _V16, _V32 = (ir.VectorType(t, LANES) for t in (_I8, _I16, _I32))


def _address(context, builder, array_type, array, offset, vector: ir.VectorType):
    """A pointer to array[offset ..] as a ``vector``."""
    data = context.make_array(array_type)(context, builder, array).data
    return _pointer(builder, data, offset, vector)


def _pointer(builder, data, offset, vector: ir.VectorType):
    """data[offset ..] (``data`` an array's data pointer) as a pointer to a ``vector``."""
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


def _spread_least(builder, vector, lows, h):
    """The unsigned minimum over the 16 uint16 lanes of ``vector`` in every lane, also
    stored at lows[h]. On x86 with SSE4.1, the horizontal minimum of 8 lanes then a
    broadcast keep it in vector registers: LLVM's own reduction takes it through a
    general register, and a line's pixels ran 1.3 times slower (``line_pair_after``, on
    the stereo benchmark's plain pair)."""
    if not _HORIZONTAL_MINIMUM:
        least = _least(builder, vector)
        builder.store(least, builder.gep(lows, [h]))
        return _splat(builder, least, _V16)
    eight = ir.VectorType(_I16, 8)
    halves = [
        builder.shuffle_vector(
            vector, vector, ir.Constant(ir.VectorType(_I32, 8), list(range(k, k + 8)))
        )
        for k in (0, 8)
    ]
    function = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(eight, [eight]), "llvm.x86.sse41.phminposuw"
    )
    least = builder.call(function, [_min(builder, *halves)])
    builder.store(builder.extract_element(least, ir.Constant(_I32, 0)), builder.gep(lows, [h]))
    return builder.shuffle_vector(least, least, ir.Constant(_V32, [0] * LANES))


def _horizontal_minimum() -> bool:
    """Whether numba compiles for this processor and it is an x86 one with SSE4.1
    (PHMINPOSUW)."""
    for_host = getattr(config, "CPU_NAME", None) in (None, "host")
    if not for_host or not binding.get_process_triple().startswith("x86_64"):
        return False
    return bool(binding.get_host_cpu_features().get("sse4.1", False))


_HORIZONTAL_MINIMUM = _horizontal_minimum()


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
        penalties = [_splat(builder, value, _V16) for value in args[11:13]]
        terms = []
        for array, offset, least in ((4, 5, 9), (6, 7, 10)):
            levels = [
                _load(
                    context, builder, ta[array], args[array], _plus(builder, args[offset], k), _V16
                )
                for k in range(3)
            ]
            predecessor = (levels, _splat(builder, args[least], _V16))
            terms.append(_term(builder, predecessor, penalties))
        value = _value(builder, costs, *terms)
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
    highest level, so the leftmost left pixel), lower keys[k ..] (uint32) where less.
    The pixel's own key is made from the least of the uint16 costs and the first lane
    that holds it: on a tile of the stereo benchmark's plain pair, a row's winners took
    1.7-1.9 ms against 2.4-2.6 ms with the least of the 16 uint32 keys."""
    signature = types.uint32(total, t, index, level, keys, k)

    def codegen(context, builder, sig, args):
        ta = sig.args
        costs = _load(context, builder, ta[0], args[0], args[1], _V16)
        above = builder.shl(builder.zext(costs, _V32), _lanes(16, _V32))
        right = builder.or_(above, builder.sub(_lanes(0xFFFF, _V32), _counted(builder, args[3])))
        old = _load(context, builder, ta[4], args[4], args[5], _V32)
        _store(context, builder, ta[4], args[4], args[5], _min(builder, old, right))
        least = _least(builder, costs)
        first = _first_lane(
            builder, builder.icmp_unsigned("==", costs, _splat(builder, least, _V16))
        )
        key = builder.shl(builder.zext(least, _I32), ir.Constant(_I32, 16))
        return builder.or_(key, builder.add(first, builder.trunc(args[2], _I32)))

    return signature, codegen


def _first_lane(builder, mask):
    """The index (uint32) of the first true lane of a 16-lane mask that has one."""
    bits = builder.bitcast(mask, _I16)
    function = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(_I16, [_I16, ir.IntType(1)]), "llvm.cttz.i16"
    )
    return builder.zext(builder.call(function, [bits, ir.Constant(ir.IntType(1), 1)]), _I32)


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


@intrinsic
def line_steps_across(typingctx, costs, lines, lows, totals, starts, places, count, penalties):
    """MGM's path costs of ``count`` pixels of a line, visited in turn, whose two
    predecessors lie on the line visited before, for bands of 16 levels (``lines``:
    ``STRIDE`` values a pixel, its band between two ``BIG`` pads, and ``STRIDE`` values
    readable before lines[0]). ``places`` (int64): the first pixel's place in ``lines``
    and ``lows`` and its predecessors' (h, q1, q2), their step from pixel to pixel, the
    first pixel's flat place p in the tile (costs and totals at 16 p; ``starts``, int32,
    the first level of its band, at p), its step, and the predecessors' flat offsets back
    from p (b1, b2); ``penalties``: (p1, p2). Per pixel as ``path_step`` on ``_moved``'s
    predecessors, with (m1, m2) = (lows[q1], lows[q2]): writes lines[STRIDE h + 1 ..] and
    lows[h] and adds to totals[16 p ..]."""
    signature = types.none(costs, lines, lows, totals, starts, places, count, penalties)

    def codegen(context, builder, sig, args):
        arrays, penalties = _line_arrays(context, builder, sig, args)
        places = cgutils.unpack_tuple(builder, args[5], 8)
        _counted_loop(builder, args[6], lambda i: _line_step(builder, arrays, penalties, places, i))
        return context.get_dummy_value()

    return signature, codegen


@intrinsic
def line_pair_after(
    typingctx, costs, lines, lows, totals, starts, first, second, counts, penalties
):
    """As ``line_steps_across`` for two lines visited at once (``first``, ``second``: the
    places of their pixel 1; ``counts``: how many pixels from there, 0 for no second line)
    where one predecessor of a pixel is the pixel visited before it in its line (q1) and
    the other lies on the line before, level with it (q2: the second line's lie on the
    first). The first line's pixel 0 is done; the second's, whose only predecessor lies
    on the first line's pixel 0, counts it twice. The pixel before stays in vector
    registers where its band starts on the pixel's level, and the second line runs
    ``SKEW`` pixels behind the first: each line's chain of dependent steps waits on
    neither memory nor the other line's, so that the processor overlaps the two."""
    signature = types.none(costs, lines, lows, totals, starts, first, second, counts, penalties)

    def codegen(context, builder, sig, args):
        arrays, penalties = _line_arrays(context, builder, sig, args)
        one, two = (cgutils.unpack_tuple(builder, args[k], 8) for k in (5, 6))
        counts = cgutils.unpack_tuple(builder, args[7], 2)
        held = [[cgutils.alloca_once(builder, _V16) for _ in range(2)] for _ in range(2)]
        _hold(builder, arrays, one[1], held[0])
        zero = ir.Constant(counts[1].type, 0)
        with builder.if_then(builder.icmp_signed(">", counts[1], zero)):
            _line_step(builder, arrays, penalties, two, ir.Constant(zero.type, -1), held[1], True)
        skew = ir.Constant(zero.type, SKEW)
        total = builder.add(counts[1], skew)
        total = builder.select(builder.icmp_signed(">", counts[0], total), counts[0], total)

        def step(i):
            with builder.if_then(builder.icmp_signed("<", i, counts[0])):
                _line_step(builder, arrays, penalties, one, i, held[0])
            j = builder.sub(i, skew)
            inside = builder.and_(
                builder.icmp_signed(">=", j, zero), builder.icmp_signed("<", j, counts[1])
            )
            with builder.if_then(inside):
                _line_step(builder, arrays, penalties, two, j, held[1])

        _counted_loop(builder, total, step)
        return context.get_dummy_value()

    return signature, codegen


SKEW = 2
"""Pixels the second line of ``line_pair_after`` runs behind the first: a pixel of the
second waits on the first line's pixel level with it, done one step before."""


def _line_arrays(context, builder, sig, args):
    """The data pointers of a line intrinsic's five arrays and its penalties as vectors."""
    arrays = [context.make_array(t)(context, builder, a).data for t, a in zip(sig.args[:5], args)]
    penalties = [_splat(builder, p, _V16) for p in cgutils.unpack_tuple(builder, args[-1], 2)]
    return arrays, penalties


def _hold(builder, arrays, place, held) -> None:
    """Keep the path costs and least (every lane) of the pixel at ``place`` in ``held``."""
    builder.store(_vector(builder, arrays[1], _times(builder, place, STRIDE, 1), _V16), held[0])
    least = builder.load(builder.gep(arrays[2], [place]))
    builder.store(_splat(builder, least, _V16), held[1])


def _line_step(builder, arrays, penalties, places, i, held=None, alone=False) -> None:
    """The path costs of the ``i``-th pixel from a line intrinsic's ``places``: its first
    predecessor from ``held`` (the pixel before, see ``_after_one``) when given, the
    second counted twice when ``alone``; the result kept in ``held``."""
    moved = builder.mul(i, places[3])
    h, q1, q2 = (builder.add(place, moved) for place in places[:3])
    p = builder.add(places[4], builder.mul(i, places[5]))
    own = builder.load(builder.gep(arrays[4], [p]))

    def shift(back):
        return builder.sub(own, builder.load(builder.gep(arrays[4], [builder.sub(p, back)])))

    two = _term(builder, _moved(builder, arrays, q2, shift(places[7])), penalties)
    if alone:
        one = two
    elif held is not None:
        one = _term(builder, _after_one(builder, arrays, held, q1, shift(places[6])), penalties)
    else:
        one = _term(builder, _moved(builder, arrays, q1, shift(places[6])), penalties)
    value = _pixel_value(builder, arrays, p, h, one, two)
    least = _spread_least(builder, value, arrays[2], h)
    if held is not None:
        builder.store(value, held[0])
        builder.store(least, held[1])


def _after_one(builder, arrays, before, place, shift):
    """The pixel visited before as a predecessor (``_moved``'s levels and least): from the
    registers where its band starts on the same level (``shift`` 0), else from ``lines``."""
    values = _chosen(
        builder,
        shift,
        lambda: _beside(builder, builder.load(before[0])) + [builder.load(before[1])],
        lambda: (
            _masked(builder, arrays, _times(builder, place, STRIDE), shift)
            + [_lows(builder, arrays, place)]
        ),
    )
    return values[:3], values[3]


def _chosen(builder, shift, unmoved, moved) -> list:
    """The vectors ``unmoved()`` gives where ``shift`` (int32) is 0, else those ``moved()``
    gives (as many, each 16 uint16 lanes): a predecessor read one way where its band
    starts on the pixel's level, the other where it must be moved."""
    same = builder.icmp_signed("==", shift, ir.Constant(shift.type, 0))
    slots: list = []
    with builder.if_else(same) as (then, other):
        with then:
            for value in unmoved():
                slots.append(cgutils.alloca_once(builder, _V16))
                builder.store(value, slots[-1])
        with other:
            for slot, value in zip(slots, moved(), strict=True):
                builder.store(value, slot)
    return [builder.load(slot) for slot in slots]


def _counted_loop(builder, count, step) -> None:
    """Emit ``step(i)`` for i = 0, 1, .. ``count`` - 1 (int64)."""
    done = cgutils.alloca_once_value(builder, ir.Constant(ir.IntType(64), 0))
    head, body, end = (builder.append_basic_block(n) for n in ("head", "body", "end"))
    builder.branch(head)
    builder.position_at_end(head)
    i = builder.load(done)
    builder.cbranch(builder.icmp_signed("<", i, count), body, end)
    builder.position_at_end(body)
    step(i)
    builder.store(builder.add(i, ir.Constant(i.type, 1)), done)
    builder.branch(head)
    builder.position_at_end(end)


def _times(builder, index, scale: int, offset: int = 0):
    """index * scale + offset (int64)."""
    return _plus(builder, builder.mul(index, ir.Constant(index.type, scale)), offset)


def _plus(builder, value, k: int):
    """value + k (``value`` an LLVM integer)."""
    return builder.add(value, ir.Constant(value.type, k))


def _vector(builder, data, offset, vector: ir.VectorType):
    """The elements data[offset ..] as one ``vector`` (unaligned)."""
    return builder.load(_pointer(builder, data, offset, vector), align=1)


def _beside(builder, band):
    """A band's path costs at the levels below, at and above each of its 16 (the pads
    ``BIG`` beyond its ends)."""
    pad = _lanes(int(BIG), _V16)
    below = builder.shuffle_vector(band, pad, ir.Constant(_V32, [LANES] + list(range(LANES - 1))))
    above = builder.shuffle_vector(band, pad, ir.Constant(_V32, list(range(1, LANES)) + [LANES]))
    return [below, band, above]


def _moved(builder, arrays, place, shift):
    """A predecessor's path costs at the levels below, at and above each of the 16 of a
    band starting ``shift`` (int32) levels above its own, ``BIG`` where those fall outside
    its band (lines[STRIDE place ..], with its pads), and its least in every lane
    (lows[place]). Where the bands start together (most pixels), the pads already give
    ``BIG`` beyond the band: its values are read as they are, without the lane masks."""
    base = _times(builder, place, STRIDE)
    levels = _chosen(
        builder,
        shift,
        lambda: [_vector(builder, arrays[1], _plus(builder, base, k), _V16) for k in range(3)],
        lambda: _masked(builder, arrays, base, shift),
    )
    return levels, _lows(builder, arrays, place)


def _lows(builder, arrays, place):
    """A predecessor's least path cost (lows[place]) in every lane."""
    return _splat(builder, builder.load(builder.gep(arrays[2], [place])), _V16)


def _masked(builder, arrays, base, shift):
    """``_moved``'s three vectors for a band starting ``shift`` levels above the one at
    lines[base ..]: each lane outside that band ``BIG``."""
    shift = builder.sext(_clamped(builder, shift, STRIDE), ir.IntType(64))
    start = builder.add(base, shift)
    lanes = ir.Constant(_V16, list(range(LANES)))
    lane = builder.add(_splat(builder, builder.trunc(shift, _I16), _V16), lanes)
    levels = []
    for k in range(3):
        loaded = _vector(builder, arrays[1], _plus(builder, start, k), _V16)
        inside = builder.icmp_unsigned(
            "<", builder.add(lane, _lanes(k, _V16)), _lanes(STRIDE, _V16)
        )
        levels.append(builder.select(inside, loaded, _lanes(int(BIG), _V16)))
    return levels


def _clamped(builder, value, bound: int):
    """``value`` (int32) within [-bound, bound]."""
    low, high = ir.Constant(value.type, -bound), ir.Constant(value.type, bound)
    value = builder.select(builder.icmp_signed("<", value, low), low, value)
    return builder.select(builder.icmp_signed(">", value, high), high, value)


def _term(builder, predecessor, penalties):
    """One predecessor's term of MGM's recursion: min(L(d), min(L(d - 1), L(d + 1)) + p1,
    m + p2) - m (``predecessor``: L at d - 1, d, d + 1, and m in every lane)."""
    levels, least = predecessor
    beside = builder.add(_min(builder, levels[0], levels[2]), penalties[0])
    best = _min(builder, _min(builder, levels[1], builder.add(least, penalties[1])), beside)
    return builder.sub(best, least)


def _value(builder, costs, one, two):
    """MGM's path costs from a pixel's census costs (uint16 lanes) and its predecessors'
    terms: 2 cost + (one + two) / 2 (integer halving)."""
    half = builder.lshr(builder.add(one, two), _lanes(1, _V16))
    return builder.add(builder.shl(costs, _lanes(1, _V16)), half)


def _pixel_value(builder, arrays, p, h, one, two):
    """A pixel's path costs (``_value``) from its costs at arrays[0][16 p ..] (uint8),
    written to lines[STRIDE h + 1 ..] and added to totals[16 p ..]."""
    cost = builder.zext(_vector(builder, arrays[0], _times(builder, p, LANES), _V8), _V16)
    value = _value(builder, cost, one, two)
    builder.store(value, _pointer(builder, arrays[1], _times(builder, h, STRIDE, 1), _V16), align=1)
    total = _pointer(builder, arrays[3], _times(builder, p, LANES), _V16)
    builder.store(builder.add(builder.load(total, align=1), value), total, align=1)
    return value


STRIDE = LANES + 2
"""Values a pixel's band of 16 levels takes in MGM's lines of path costs: the band and a
pad either side."""
