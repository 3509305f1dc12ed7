"""The vector steps of ``pipeline.matching.simd`` against the same formulas in numpy, on
random values over their whole ranges, at offsets that are not multiples of 16."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

from pipeline.matching.simd import (
    BIG,
    LANES,
    STRIDE,
    census_step,
    least_apart,
    line_steps_across,
    line_steps_after,
    path_step,
    winner_step,
)

RNG = np.random.default_rng(11)
ROOT = Path(__file__).resolve().parents[2]


@numba.njit
def _path(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2):
    return path_step(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2)


@numba.njit
def _after(costs, lines, lows, totals, starts, places, count, penalties):
    line_steps_after(costs, lines, lows, totals, starts, places, count, penalties)


@numba.njit
def _across(costs, lines, lows, totals, starts, places, count, penalties):
    line_steps_across(costs, lines, lows, totals, starts, places, count, penalties)


@numba.njit
def _census(codes, at, code, ok, half, out, o):
    census_step(codes, at, code, ok, half, out, o)


@numba.njit
def _winner(total, t, index, level, keys, k):
    return winner_step(total, t, index, level, keys, k)


@numba.njit
def _apart(total, t, index, top):
    return least_apart(total, t, index, top)


def test_path_step_is_mgm_recursion_over_16_levels():
    cost = RNG.integers(0, 25, 40).astype(np.uint8)
    one = RNG.integers(0, 97, 40).astype(np.uint16)
    two = RNG.integers(0, 97, 40).astype(np.uint16)
    out = np.zeros(40, np.uint16)
    total = RNG.integers(0, 500, 40).astype(np.uint16)
    before = total.copy()
    c, at, o1, o2, p1, p2 = 3, 5, 7, 11, np.uint16(8), np.uint16(48)
    m1, m2 = np.uint16(one[o1 + 1 : o1 + 17].min()), np.uint16(two[o2 + 1 : o2 + 17].min())
    least = _path(
        cost,
        np.uint64(c),
        out,
        np.uint64(at),
        one,
        np.uint64(o1),
        two,
        np.uint64(o2),
        total,
        m1,
        m2,
        p1,
        p2,
    )

    terms = _term(one, o1, m1, p1, p2) + _term(two, o2, m2, p1, p2)
    expected = 2 * cost[c : c + LANES].astype(int) + terms // 2
    np.testing.assert_array_equal(out[at : at + LANES], expected)
    assert np.all(out[:at] == 0) and np.all(out[at + LANES :] == 0)
    np.testing.assert_array_equal(total[c : c + LANES], before[c : c + LANES] + expected)
    np.testing.assert_array_equal(
        np.delete(total, np.s_[c : c + LANES]), np.delete(before, np.s_[c : c + LANES])
    )
    assert least == expected.min()


def _term(path, o, m, p1, p2):
    """One predecessor's term of MGM's recursion (``path[o ..]``: its levels from the one
    below the first), in numpy."""
    below, same, above = (path[o + s : o + s + LANES].astype(int) for s in range(3))
    best = np.minimum(np.minimum(same, int(m) + int(p2)), np.minimum(below, above) + int(p1))
    return best - int(m)


def _moved(band: np.ndarray, shift: int) -> np.ndarray:
    """A band's 18 values (its 16 levels between two pads) on the levels of a band
    starting ``shift`` levels above its own, BIG beyond them."""
    out = np.full(STRIDE, BIG, np.int64)
    for j in range(STRIDE):
        if 0 <= j + shift < STRIDE:
            out[j] = band[j + shift]
    return out


def _line_case(after: bool):
    """Two lines of n pixels as MGM's aggregation holds them (a band of 16 levels between
    two BIG pads a pixel, places 0 .. n - 1 the line before, n .. 2n - 1 this one, pixel
    0 of this one done, one band of other values before them), costs and totals of a
    tile n pixels wide whose row 1 is this line, and band starts that move by up to 20
    levels from pixel to pixel. The predecessors of pixel x: x - 1 in this line and x in
    the line before (``after``), or x - 1 and x + 1 in the line before; the recursion in
    numpy over pixels 1 .. n - 2."""
    n = 24
    buffer = np.full((2 * n + 3) * STRIDE, BIG, np.uint16)
    buffer[:STRIDE] = RNG.integers(0, 97, STRIDE)
    lines = buffer[STRIDE:]
    bands = lines.reshape(-1, STRIDE)
    bands[: n + 1, 1:-1] = RNG.integers(0, 97, (n + 1, LANES))
    lows = np.zeros(2 * n, np.uint16)
    lows[: n + 1] = bands[: n + 1, 1:-1].min(axis=1)
    costs = RNG.integers(0, 25, 2 * n * LANES).astype(np.uint8)
    totals = RNG.integers(0, 500, 2 * n * LANES).astype(np.uint16)
    starts = np.where(RNG.random(2 * n) < 0.5, 0, RNG.integers(-20, 21, 2 * n)).astype(np.int32)
    back = (1, n) if after else (n + 1, n - 1)
    places = (n + 1, n if after else 0, 1 if after else 2, 1, n + 1, 1, *back)
    expected = lines.copy().reshape(-1, STRIDE).astype(np.int64)
    expected_totals = totals.copy()
    for x in range(1, n - 1):
        p = n + x
        terms = 0
        for q, b in zip((n + x - 1, x) if after else (x - 1, x + 1), back):
            moved = _moved(expected[q], int(starts[p] - starts[p - b]))
            terms = terms + _term(moved, 0, expected[q, 1:-1].min(), 8, 48)
        value = 2 * costs[p * LANES : (p + 1) * LANES].astype(int) + terms // 2
        expected[p, 1:-1] = value
        expected_totals[p * LANES : (p + 1) * LANES] += value.astype(np.uint16)
    state = (costs, lines, lows, totals, starts, places, n - 2, (np.uint16(8), np.uint16(48)))
    return state, expected, expected_totals


def test_line_steps_follow_the_recursion_onto_moved_bands():
    for after, run in ((True, _after), (False, _across)):
        state, expected, expected_totals = _line_case(after)
        lines, lows, totals = state[1], state[2], state[3]
        run(*state)
        np.testing.assert_array_equal(lines.reshape(-1, STRIDE), expected)
        np.testing.assert_array_equal(totals, expected_totals)
        inner = slice(len(lows) // 2 + 1, len(lows) - 1)  # pixels 1 .. n - 2 of this line
        np.testing.assert_array_equal(lows[inner], expected[inner, 1:-1].min(axis=1))


def test_census_step_counts_differing_bits_and_marks_no_data():
    codes = RNG.integers(0, 2**24, 40, dtype=np.uint32)
    ok = RNG.random(40) < 0.7
    out = np.full(40, 99, np.uint8)
    code, at, o, half = np.uint32(RNG.integers(0, 2**24)), 9, 4, np.uint8(12)
    _census(codes, np.uint64(at), code, ok, half, out, np.uint64(o))
    bits = np.array([bin(int(v) ^ int(code)).count("1") for v in codes[at : at + LANES]])
    np.testing.assert_array_equal(out[o : o + LANES], np.where(ok[at : at + LANES], bits, half))
    assert np.all(out[:o] == 99) and np.all(out[o + LANES :] == 99)


def test_winner_step_keys_give_lowest_level_and_leftmost_pixel():
    total = RNG.integers(0, 40, 40).astype(np.uint16)  # small range: ties are common
    keys = RNG.integers(0, 2**32, 50, dtype=np.uint64).astype(np.uint32)
    before = keys.copy()
    t, index, level, k = 6, 16, 21, 13
    key = _winner(total, np.uint64(t), np.uint64(index), np.uint64(level), keys, np.uint64(k))
    summed = total[t : t + LANES].astype(np.int64)
    top = int(np.argmin(summed))  # numpy's argmin: the first (lowest) of equal minima
    assert key == (int(summed[top]) << 16) | (index + top)
    right = ((summed << 16) | (0xFFFF - (level + np.arange(LANES)))).astype(np.uint32)
    np.testing.assert_array_equal(keys[k : k + LANES], np.minimum(before[k : k + LANES], right))
    np.testing.assert_array_equal(
        np.delete(keys, np.s_[k : k + LANES]), np.delete(before, np.s_[k : k + LANES])
    )


def test_least_apart_skips_the_levels_next_to_the_top():
    total = RNG.integers(0, 800, 40).astype(np.uint16)
    t = 5
    for index, top in ((0, 0), (0, 7), (0, 15), (16, 3), (16, 16), (16, 31), (32, 16)):
        levels = index + np.arange(LANES)
        kept = total[t : t + LANES][np.abs(levels - top) > 1]
        least = _apart(total, np.uint64(t), np.uint64(index), np.uint64(top))
        assert least == (kept.min() if kept.size else 0xFFFF)


def test_line_steps_on_a_generic_target_follow_the_same_recursion():
    """numba compiling for a generic processor: the least of a band through LLVM's own
    reduction instead of SSE4.1's horizontal minimum, the same path costs."""
    script = (
        "from pipeline.matching import simd\n"
        "assert not simd._HORIZONTAL_MINIMUM\n"
        "from tests.pipeline import test_simd\n"
        "test_simd.test_line_steps_follow_the_recursion_onto_moved_bands()\n"
    )
    env = {**os.environ, "NUMBA_CPU_NAME": "generic"}
    subprocess.run([sys.executable, "-c", script], check=True, env=env, cwd=ROOT)
