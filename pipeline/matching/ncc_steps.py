"""The NCC sweep's work at one left pixel as explicit LLVM vector code, 8 float32 levels a
step (docs/architecture.md, ``pipeline/matching/``; the MGM steps and their helpers are in
``pipeline.matching.simd``).

numba's own loops over a pixel's levels were three (the column sums' update, the box sums'
slide with the scores and the pixel's best, the right pixels' winners), each vectorised
behind run-time checks that its arrays do not overlap, set up anew at every pixel: a cell
of the stereo benchmark's plain pair searches 16 levels, two steps. Here one loop of whole
8-level steps does all of it with no checks; the caller guarantees that the arrays
written (``column``, ``box``, ``scores``, ``keys``) overlap nothing a step reads. In one
process, in turns, on the plain pair at 64 levels, the sweep with fixed 16-level cells
took 0.84-0.85 times the time of the three loops (three runs of 13-21 rounds) and the
whole coarse-to-fine match 0.86 times, with the same disparities, scores and left-right
checks bit for bit.
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from pipeline.matching.simd import _counted_loop, _lanes, _pointer, _splat

STEP = 8
"""Levels a step takes: 8 float32 lanes, one AVX2 register."""
_F32, _I32, _I64 = ir.FloatType(), ir.IntType(32), ir.IntType(64)
_VF, _VI = ir.VectorType(_F32, STEP), ir.VectorType(_I32, STEP)
_LOWEST = _lanes(-(2**31), _VI)


@intrinsic
def pixel_levels(
    typingctx, column, right, box, a_r, b_r, scores, keys, places, values, mask, count, scoring
):
    """One left pixel's ``count`` levels from the cell's first (d = 0, 1, ..), in whole steps
    of 8: the levels of the last step beyond ``count`` are computed, then left out.

    The arrays are 1-D, float32 but for the int32 ``keys`` (given one by one: numba's
    parallel passes see that the step writes them); ``places`` (uint64): the column sums'
    entering column (c) and leaving one (o), the right image's entering and leaving rows
    there (i, j), the right pixel under the left one (p, for a_r and b_r), the pixel's
    first right winner (k); ``values`` (float32): the entering and leaving left values
    (v_i, v_j), the leaving column's weight w (1, or 0 for the row's first pixel), the left
    window's mean and inverse deviation. Per level: column[c + d] += v_i right[i + d] -
    v_j right[j + d]; box[d] += column[c + d] - w column[o + d]; scores[d] = (box[d] a_r[p
    + d] - mean b_r[p + d]) inv; and where ``scoring`` and d < ``count``, keys[k + d]
    raised to the right key (``_keep_keys``). Returns the highest left key of the levels
    below ``count`` where scoring, else 0. Every array holds the whole steps it is read or
    written at.
    """
    arrays = (column, right, box, a_r, b_r, scores, keys)
    signature = types.int32(*arrays, places, values, mask, count, scoring)

    def codegen(context, builder, sig, args):
        data = [context.make_array(t)(context, builder, a).data for t, a in zip(sig.args, args[:7])]
        at = cgutils.unpack_tuple(builder, args[7], 6)
        values = [_splat(builder, v, _VF) for v in cgutils.unpack_tuple(builder, args[8], 5)]
        mask, count, scoring = _splat(builder, args[9], _VI), args[10], args[11]
        high = cgutils.alloca_once_value(builder, _LOWEST)
        steps = builder.udiv(
            builder.add(count, ir.Constant(_I64, STEP - 1)), ir.Constant(_I64, STEP)
        )
        count = _splat(builder, builder.trunc(count, _I32), _VI)

        def step(s):
            d = builder.mul(s, ir.Constant(_I64, STEP))
            score = _scores(builder, data, at, values, d)
            level = builder.add(
                _splat(builder, builder.trunc(d, _I32), _VI), ir.Constant(_VI, list(range(STEP)))
            )
            real = builder.icmp_signed("<", level, count)
            place = _pointer(builder, data[6], builder.add(at[5], d), _VI)
            old = builder.load(place, align=1)
            raised = _keep_keys(builder, score, mask, level, real, high, old)
            builder.store(builder.select(scoring, raised, old), place, align=1)

        _counted_loop(builder, steps, step)
        reduce = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_I32, [_VI]), "llvm.vector.reduce.smax.v8i32"
        )
        top = builder.call(reduce, [builder.load(high)])
        return builder.select(scoring, top, ir.Constant(_I32, 0))

    return signature, codegen


def _scores(builder, data, at, values, d):
    """The column sums' update, the box sums' slide and the scores at the 8 levels from
    ``d``, stored; the scores also returned (0 where the inverse deviation is)."""
    column, right, box, a_r, b_r, scores = data[:6]
    c, o, i, j, p, _ = at
    v_i, v_j, weight, mean, inv = values
    fused = _fused(builder)

    def vector(base, place):
        return _pointer(builder, base, builder.add(place, d), _VF)

    entering = builder.load(vector(column, c), align=1)
    moved = fused(v_i, builder.load(vector(right, i), align=1), entering)
    sums = fused(builder.fneg(v_j), builder.load(vector(right, j), align=1), moved)
    builder.store(sums, vector(column, c), align=1)
    old = builder.load(_pointer(builder, box, d, _VF), align=1)
    slid = fused(
        builder.fneg(weight), builder.load(vector(column, o), align=1), builder.fadd(old, sums)
    )
    builder.store(slid, _pointer(builder, box, d, _VF), align=1)
    centred = builder.fmul(mean, builder.load(vector(b_r, p), align=1))
    raw = fused(slid, builder.load(vector(a_r, p), align=1), builder.fneg(centred))
    score = builder.fmul(raw, inv)
    builder.store(score, _pointer(builder, scores, d, _VF), align=1)
    return score


def _fused(builder):
    """a * b + c on float32 vectors, fused where the processor can (``llvm.fmuladd``)."""
    function = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(_VF, [_VF, _VF, _VF]), "llvm.fmuladd.v8f32"
    )
    return lambda a, b, c: builder.call(function, [a, b, c])


def _keep_keys(builder, score, mask, level, real, high, keys):
    """Raise ``high`` (a vector's slot) to the left keys of 8 scores at levels ``level``
    and return ``keys`` raised to their right keys, at the levels where ``real`` only. A
    key is an int32 that orders the scores, ties broken by the level: the score's bits
    where above 0 (their integer order is the float order), else 0 (no match keeps a
    score below 0: ``match`` takes min_score >= 0), with the low bits ``mask`` replaced by
    the level, ``mask`` - level for the left key (the lowest level on ties), the level for
    the right one (the first left pixel on ties: left pixels come in increasing x, so in
    decreasing d for one right pixel). Scores closer than the dropped bits (a relative
    2^-16 with 128 levels) count as ties."""
    bits = builder.bitcast(score, _VI)
    zero = _lanes(0, _VI)
    positive = builder.select(builder.icmp_signed(">", bits, zero), bits, zero)
    kept = builder.and_(positive, builder.not_(mask))
    left = builder.select(real, builder.or_(kept, builder.sub(mask, level)), _LOWEST)
    best = builder.load(high)
    builder.store(builder.select(builder.icmp_signed(">", left, best), left, best), high)
    right = builder.or_(kept, level)
    higher = builder.and_(real, builder.icmp_signed(">", right, keys))
    return builder.select(higher, right, keys)
