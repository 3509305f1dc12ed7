"""Sub-pixel disparity by a gradient fit on the images (one Lucas-Kanade step).

A parabola through three correlation scores pulls the disparities towards whole levels
(pixel locking): the NCC peak is not a parabola. Here each left pixel's disparity d0 is
refined on the images themselves: within the (2r+1)^2 window, the right image is sampled
along the row at x + d0, both windows are centred on their means and the right one scaled
to the left one's deviation (the NCC's invariance to gain and offset), and the shift t
minimising the squared difference to first order is t = sum(e g) / sum(g^2), e the
left-minus-right difference and g the mean of the two windows' row gradients (symmetric:
its error is of third order in t, where the right gradient alone leaves one of second
order). One step from the matcher's estimate (within a few tenths of a level) suffices;
the window's moments are summed in one pass. The right rows are interpolated by cubic
B-splines (exact at the samples; cubic convolution, whose smoothing varies more with the
fraction, left a residual locking on a synthetic pair). A step beyond ``MAX_STEP`` or a
window touching no data leaves the pixel invalid.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.ndimage import spline_filter1d

MAX_STEP = 1.0
"""Largest total change (levels) a refinement may make to its starting disparity."""


def refine(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, radius: int) -> np.ndarray:
    """The disparity (left x matches right x + d, levels; NaN where invalid) refined to
    sub-pixel on the rectified images (float32, NaN for no data); float32, NaN where
    invalid or where the fit failed."""
    left_c, right_c = _spline_rows(left), _spline_rows(right)
    gradient = np.full(left_c.shape, np.nan, np.float32)
    gradient[:, 1:-1] = 0.5 * (left_c[:, 2:] - left_c[:, :-2])
    gradient[:, 1:-1][~np.isfinite(left[:, 2:] + left[:, :-2])] = np.nan
    out = np.full(disparity.shape, np.nan, np.float32)
    disparity = np.ascontiguousarray(disparity, np.float32)
    _refine(np.ascontiguousarray(left, np.float32), gradient, right_c, disparity, radius, out)
    return out


def _spline_rows(image: np.ndarray) -> np.ndarray:
    """Cubic B-spline coefficients along the rows, NaN where the image is (no data is
    filled by the image's mean for the filter: its influence on the coefficients decays
    by 0.27 a column)."""
    finite = np.isfinite(image)
    fill = float(image[finite].mean()) if finite.any() else 0.0
    coefficients = spline_filter1d(np.where(finite, image, fill), 3, axis=1, mode="mirror")
    return np.where(finite, coefficients, np.nan).astype(np.float32)


FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
"""fastmath without the no-NaN assumption: no data travels through the sums as NaN."""


@numba.njit(cache=True, parallel=True, fastmath=FAST)
def _refine(left, gradient, right, disparity, r, out):
    h, w = left.shape
    wr = right.shape[1]
    for y in numba.prange(r, h - r):
        for x in range(r, w - r):
            d = disparity[y, x]
            if np.isfinite(d) and x + d - r >= 2 and x + d + r <= wr - 3:
                step = _step(left, gradient, right, y, x, d, r)
                if abs(step) <= MAX_STEP:  # False for NaN
                    out[y, x] = d + step


@numba.njit(cache=True, fastmath=FAST)
def _step(left, gradient, right, y, x, d, r):
    """The Gauss-Newton step of the shift at disparity d, from the window's moments in one
    pass (NaN where a window touches no data or the fit is degenerate)."""
    base = np.int64(np.floor(d))
    c0, c1, c2, c3 = _cubic_weights(d - base)
    g0, g1, g2, g3 = _cubic_slopes(d - base)
    sl = sll = sgl = slgl = sglgl = 0.0  # left: l, l^2, gl, l gl, gl^2
    sv = svv = sgv = svgv = sgvgv = 0.0  # right: v, v^2, gv, v gv, gv^2
    slgv = svgl = sglgv = 0.0  # cross terms
    for i in range(-r, r + 1):
        row = y + i
        for j in range(x - r, x + r + 1):
            u, gl = left[row, j], gradient[row, j]
            at = j + base
            p0, p1, p2, p3 = (
                right[row, at - 1],
                right[row, at],
                right[row, at + 1],
                right[row, at + 2],
            )
            v = c0 * p0 + c1 * p1 + c2 * p2 + c3 * p3
            gv = g0 * p0 + g1 * p1 + g2 * p2 + g3 * p3
            sl += u
            sll += u * u
            sgl += gl
            slgl += u * gl
            sglgl += gl * gl
            sv += v
            svv += v * v
            sgv += gv
            svgv += v * gv
            sgvgv += gv * gv
            slgv += u * gv
            svgl += v * gl
            sglgv += gl * gv
    n = (2 * r + 1) ** 2
    ml, mv = sl / n, sv / n
    left_var, right_var = sll - n * ml * ml, svv - n * mv * mv
    if not (left_var > 1e-8 * n and right_var > 1e-8 * n):
        return np.nan
    a = np.sqrt(left_var / right_var)  # the right window scaled to the left's deviation
    num = (slgl - ml * sgl) + a * (slgv - ml * sgv) - a * (svgl - mv * sgl)
    num -= a * a * (svgv - mv * sgv)
    den = 0.5 * (sglgl + 2 * a * sglgv + a * a * sgvgv)
    return num / den if den > 0.0 else np.nan


@numba.njit(cache=True, inline="always")
def _cubic_weights(f):
    """Cubic B-spline weights of the coefficients at -1, 0, 1, 2 for offset f in [0, 1)."""
    g = 1.0 - f
    return (
        g**3 / 6,
        (3 * f**3 - 6 * f * f + 4) / 6,
        (-3 * f**3 + 3 * f * f + 3 * f + 1) / 6,
        f**3 / 6,
    )


@numba.njit(cache=True, inline="always")
def _cubic_slopes(f):
    """Derivatives in f of the weights of ``_cubic_weights`` (the spline's slope)."""
    g = 1.0 - f
    return (-0.5 * g * g, (3 * f * f - 4 * f) / 2, (-3 * f * f + 2 * f + 1) / 2, 0.5 * f * f)
