"""The vector steps of ``pipeline.matching.simd`` against the same formulas in numpy, on
random values over their whole ranges, at offsets that are not multiples of 16."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

from pipeline.matching import simd
from pipeline.matching.simd import BIG, LANES, STRIDE

RNG = np.random.default_rng(11)
ROOT = Path(__file__).resolve().parents[2]


@numba.njit
def _path(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2):
    return simd.path_step(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2)


@numba.njit
def _pair(costs, lines, lows, totals, starts, first, second, counts, penalties):
    simd.line_pair_after(costs, lines, lows, totals, starts, first, second, counts, penalties)


@numba.njit
def _across(costs, lines, lows, totals, starts, places, count, penalties):
    simd.line_steps_across(costs, lines, lows, totals, starts, places, count, penalties)


@numba.njit
def _census(codes, at, code, ok, half, out, o):
    simd.census_step(codes, at, code, ok, half, out, o)


@numba.njit
def _winner(total, t, index, level, keys, k):
    return simd.winner_step(total, t, index, level, keys, k)


@numba.njit
def _apart(total, t, index, top):
    return simd.least_apart(total, t, index, top)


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


N = 24
"""Pixels a line of the line steps' cases."""


def _lines_case():
    """Three lines of N pixels as MGM's aggregation holds them (a band of 16 levels
    between two BIG pads a pixel, line k at places k N .. k N + N - 1, one band of other
    values before them all), line 0 and pixel 0 of line 1 done; costs and totals of a tile
    N pixels wide whose row k is line k, band starts that move by up to 20 levels from
    pixel to pixel."""
    buffer = np.full((3 * N + 3) * STRIDE, BIG, np.uint16)
    buffer[:STRIDE] = RNG.integers(0, 97, STRIDE)
    lines = buffer[STRIDE:]
    bands = lines.reshape(-1, STRIDE)
    bands[: N + 1, 1:-1] = RNG.integers(0, 97, (N + 1, LANES))
    lows = np.zeros(3 * N, np.uint16)
    lows[: N + 1] = bands[: N + 1, 1:-1].min(axis=1)
    costs = RNG.integers(0, 25, 3 * N * LANES).astype(np.uint8)
    totals = RNG.integers(0, 500, 3 * N * LANES).astype(np.uint16)
    starts = np.where(RNG.random(3 * N) < 0.5, 0, RNG.integers(-20, 21, 3 * N)).astype(np.int32)
    return lines, lows, costs, totals, starts


def _recursion(case, pixels):
    """The bands and totals after MGM's recursion in numpy over ``pixels`` in turn, each
    (p, q1, q2): its place (in the lines and the tile) and its predecessors' (q1 = q2:
    the one counted twice)."""
    lines, _, costs, totals, starts = case
    bands = lines.copy().reshape(-1, STRIDE).astype(np.int64)
    totals = totals.copy()
    for p, q1, q2 in pixels:
        terms = sum(
            _term(_moved(bands[q], int(starts[p] - starts[q])), 0, bands[q, 1:-1].min(), 8, 48)
            for q in (q1, q2)
        )
        value = 2 * costs[p * LANES : (p + 1) * LANES].astype(int) + terms // 2
        bands[p, 1:-1] = value
        totals[p * LANES : (p + 1) * LANES] += value.astype(np.uint16)
    return bands, totals


def _check(case, pixels, expected) -> None:
    """The case's arrays after the intrinsic ran: as ``expected`` by ``_recursion``."""
    lines, lows, _, totals, _ = case
    bands, expected_totals = expected
    np.testing.assert_array_equal(lines.reshape(-1, STRIDE), bands)
    np.testing.assert_array_equal(totals, expected_totals)
    done = [p for p, _, _ in pixels]
    np.testing.assert_array_equal(lows[done], bands[done, 1:-1].min(axis=1))


def test_line_steps_across_follow_the_recursion_onto_moved_bands():
    """Line 1's pixels 1 .. N - 2, predecessors x - 1 and x + 1 on line 0."""
    case = _lines_case()
    pixels = [(N + x, x - 1, x + 1) for x in range(1, N - 1)]
    expected = _recursion(case, pixels)
    places = (N + 1, 0, 2, 1, N + 1, 1, N + 1, N - 1)
    lines, lows, costs, totals, starts = case
    _across(costs, lines, lows, totals, starts, places, N - 2, (np.uint16(8), np.uint16(48)))
    _check(case, pixels, expected)


def test_line_pair_after_follows_the_recursion_on_both_lines():
    """Lines 1 and 2 at once, the predecessors of pixel x the pixel before it and x on the
    line before; line 2's pixel 0 counts line 1's pixel 0 twice. Then line 1 alone."""
    for second in (True, False):
        case = _lines_case()
        pixels = [(N + x, N + x - 1, x) for x in range(1, N)]
        if second:
            pixels += [(2 * N, N, N)] + [(2 * N + x, 2 * N + x - 1, N + x) for x in range(1, N)]
        expected = _recursion(case, pixels)
        first = (N + 1, N, 1, 1, N + 1, 1, 1, N)
        following = (2 * N + 1, 2 * N, N + 1, 1, 2 * N + 1, 1, 1, N)
        lines, lows, costs, totals, starts = case
        counts = (N - 1, N - 1 if second else 0)
        _pair(
            costs,
            lines,
            lows,
            totals,
            starts,
            first,
            following,
            counts,
            (np.uint16(8), np.uint16(48)),
        )
        _check(case, pixels, expected)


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
        "test_simd.test_line_steps_across_follow_the_recursion_onto_moved_bands()\n"
        "test_simd.test_line_pair_after_follows_the_recursion_on_both_lines()\n"
    )
    env = {**os.environ, "NUMBA_CPU_NAME": "generic"}
    subprocess.run([sys.executable, "-c", script], check=True, env=env, cwd=ROOT)
