"""The vector steps of ``pipeline.matching.simd`` against the same formulas in numpy, on
random values over their whole ranges, at offsets that are not multiples of 16."""

from __future__ import annotations

import numba
import numpy as np

from pipeline.matching.simd import LANES, census_step, least_apart, path_step, winner_step

RNG = np.random.default_rng(11)


@numba.njit
def _path(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2):
    return path_step(cost, c, out, at, one, o1, two, o2, total, m1, m2, p1, p2)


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

    def term(path, o, m):
        below, same, above = (path[o + s : o + s + LANES].astype(int) for s in range(3))
        return np.minimum(
            np.minimum(same, int(m) + int(p2)), np.minimum(below, above) + int(p1)
        ) - int(m)

    expected = 2 * cost[c : c + LANES].astype(int) + (term(one, o1, m1) + term(two, o2, m2)) // 2
    np.testing.assert_array_equal(out[at : at + LANES], expected)
    assert np.all(out[:at] == 0) and np.all(out[at + LANES :] == 0)
    np.testing.assert_array_equal(total[c : c + LANES], before[c : c + LANES] + expected)
    np.testing.assert_array_equal(
        np.delete(total, np.s_[c : c + LANES]), np.delete(before, np.s_[c : c + LANES])
    )
    assert least == expected.min()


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
