"""Sub-pixel disparity by gradient fits on the images (Lucas-Kanade): a translation step,
or an affine-adaptive window.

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

A square window assumes the disparity constant over it; on sloping ground it is not, and
the step is biased by the relief within the window. The affine-adaptive window (as ASP's
subpixel mode 2) lets the disparity within the window be a plane, d + t + a (x' - x) +
b (y' - y): each Gauss-Newton iteration samples the right image along that plane, then
solves the weighted least squares of e against g (1, x' - x, y' - y) for the changes of
(t, a, b); Gaussian weights keep the fit local. On the stereo benchmark's pair it took
the disparity's NMAD from 0.196 to 0.122 px, at about 3.4 times the translation step's
cost (6.8 s against 2.0 s added to the stereo stage; 5.5 s since each row's samples are
checked against the image at its ends and a translation takes one set of spline weights
for the whole window; README Performance).
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
from scipy.ndimage import spline_filter1d

MAX_STEP = 1.0
"""Largest total change (levels) a refinement may make to its starting disparity."""
MAX_SLOPE = 0.5
"""Steepest disparity slope (levels per pixel) an affine-adaptive window may take."""
AFFINE_SIGMA = 0.5
"""The affine fit's Gaussian weights: their sigma in window radii."""
AFFINE_ITERATIONS = 3
AFFINE_TOLERANCE = 1e-3
"""The affine fit stops when a step moves the centre's disparity by less (levels)."""


def refine(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, radius: int) -> np.ndarray:
    """The disparity (left x matches right x + d, levels; NaN where invalid) refined to
    sub-pixel on the rectified images (float32, NaN for no data) by one translation step;
    float32, NaN where invalid or where the fit failed."""
    return _refined(_refine, left, right, disparity, radius)


def refine_affine(
    left: np.ndarray, right: np.ndarray, disparity: np.ndarray, radius: int
) -> np.ndarray:
    """The disparity refined as ``refine`` does, but with an affine-adaptive window: the
    disparity within the window is a plane, d + t + a (x' - x) + b (y' - y), and its
    three parameters are fitted by Gauss-Newton (``AFFINE_ITERATIONS`` at most) with
    Gaussian weights of sigma ``AFFINE_SIGMA`` x ``radius``; the window's centre takes
    d + t. A slope steeper than ``MAX_SLOPE`` or a step beyond ``MAX_STEP`` leaves the
    pixel invalid."""
    weights = _gaussian_window(radius, AFFINE_SIGMA * radius)
    return _refined(_refine_affine, left, right, disparity, radius, weights)


def _refined(
    kernel: Callable[..., None],
    left: np.ndarray,
    right: np.ndarray,
    disparity: np.ndarray,
    radius: int,
    *extra: np.ndarray,
) -> np.ndarray:
    """A refinement ``kernel``'s output (float32, NaN where it leaves the pixel invalid)
    on the prepared images (``_prepared``), the disparity and ``extra`` arguments."""
    left_32, gradient, right_c = _prepared(left, right)
    out = np.full(disparity.shape, np.nan, np.float32)
    kernel(
        left_32, gradient, right_c, np.ascontiguousarray(disparity, np.float32), radius, *extra, out
    )
    return out


def _prepared(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The left image (float32), its row gradient on its spline (NaN next to no data) and
    the right image's spline coefficients along the rows."""
    left_c, right_c = _spline_rows(left), _spline_rows(right)
    gradient = np.full(left_c.shape, np.nan, np.float32)
    gradient[:, 1:-1] = 0.5 * (left_c[:, 2:] - left_c[:, :-2])
    gradient[:, 1:-1][~np.isfinite(left[:, 2:] + left[:, :-2])] = np.nan
    return np.ascontiguousarray(left, np.float32), gradient, right_c


def _gaussian_window(radius: int, sigma: float) -> np.ndarray:
    """Weights (2 radius + 1)^2 of a Gaussian of ``sigma`` px about the window's centre."""
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    return np.exp(-(offsets[:, None] ** 2 + offsets[None, :] ** 2) / (2 * sigma * sigma))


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
    weights, slopes = _cubic_weights(d - base), _cubic_slopes(d - base)
    sl = sll = sgl = slgl = sglgl = 0.0  # left: l, l^2, gl, l gl, gl^2
    sv = svv = sgv = svgv = sgvgv = 0.0  # right: v, v^2, gv, v gv, gv^2
    slgv = svgl = sglgv = 0.0  # cross terms
    for i in range(-r, r + 1):
        row = y + i
        for j in range(x - r, x + r + 1):
            u, gl = left[row, j], gradient[row, j]
            v, gv = _spline_at(right, row, j + base, weights, slopes)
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
def _spline_at(coefficients, row, base, weights, slopes):
    """The spline's value and slope along the row at column ``base`` + f, given the
    weights and slopes of f (``_cubic_weights``, ``_cubic_slopes``)."""
    p0, p1, p2, p3 = (
        coefficients[row, base - 1],
        coefficients[row, base],
        coefficients[row, base + 1],
        coefficients[row, base + 2],
    )
    c0, c1, c2, c3 = weights
    g0, g1, g2, g3 = slopes
    return c0 * p0 + c1 * p1 + c2 * p2 + c3 * p3, g0 * p0 + g1 * p1 + g2 * p2 + g3 * p3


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


@numba.njit(cache=True, parallel=True, fastmath=FAST)
def _refine_affine(left, gradient, right, disparity, r, weights, out):
    h, w = left.shape
    k = 2 * r + 1
    for y in numba.prange(r, h - r):
        samples = np.empty((2, k, k))  # the right window's values and row slopes
        for x in range(r, w - r):
            d = disparity[y, x]
            if np.isfinite(d):
                plane = _affine_fit(left, gradient, right, y, x, d, r, weights, samples)
                if abs(plane) <= MAX_STEP:  # False for NaN
                    out[y, x] = d + plane


@numba.njit(cache=True, fastmath=FAST)
def _affine_fit(left, gradient, right, y, x, d, r, weights, samples):
    """The change t of the centre's disparity from ``d`` fitted with an affine-adaptive
    window (NaN where the right window leaves the image, touches no data, is flat, or the
    plane's slope exceeds ``MAX_SLOPE``)."""
    total, ml, left_var = _moments(left[y - r : y + r + 1, x - r : x + r + 1], weights)
    t = a = b = 0.0
    for _ in range(AFFINE_ITERATIONS):
        if not _sample_plane(right, y, x, d + t, a, b, r, samples):
            return np.nan
        dt, da, db = _plane_step(left, gradient, samples, y, x, r, weights, ml, left_var, a)
        t, a, b = t + dt, a + da, b + db
        if not (abs(a) <= MAX_SLOPE and abs(b) <= MAX_SLOPE and abs(t) <= MAX_STEP):
            return np.nan  # NaN too
        if abs(dt) < AFFINE_TOLERANCE:
            break
    return t


@numba.njit(cache=True, fastmath=FAST)
def _moments(window, weights):
    """The weights' sum, and the weighted mean and variance of a window's values."""
    total = mean = square = 0.0
    for i in range(window.shape[0]):
        for j in range(window.shape[1]):
            value, c = window[i, j], weights[i, j]
            total += c
            mean += c * value
            square += c * value * value
    mean /= total
    return total, mean, square / total - mean * mean


@numba.njit(cache=True, fastmath=FAST)
def _sample_plane(right, y, x, d, a, b, r, samples):
    """The right image (spline coefficients) and its row slope at x' + d + a (x' - x) +
    b (y' - y) over the window into ``samples``; False where that leaves the image (each
    row's samples increase along it: |a| <= ``MAX_SLOPE``, so its ends bound them)."""
    wr = right.shape[1]
    for i in range(-r, r + 1):
        start, stop = x + d + b * i - (1 + a) * r, x + d + b * i + (1 + a) * r
        if not (np.floor(start) >= 1 and np.floor(stop) + 2 < wr):  # False for NaN too
            return False
    translation = a == 0.0 and b == 0.0  # then one fraction serves the whole window
    centre = np.floor(x + d)
    weights, slopes = _cubic_weights(x + d - centre), _cubic_slopes(x + d - centre)
    for i in range(-r, r + 1):
        for j in range(-r, r + 1):
            if translation:
                base = np.int64(centre) + j
            else:
                at = x + j + d + a * j + b * i
                base = np.int64(np.floor(at))
                weights, slopes = _cubic_weights(at - base), _cubic_slopes(at - base)
            samples[0, i + r, j + r], samples[1, i + r, j + r] = _spline_at(
                right, y + i, base, weights, slopes
            )
    return True


@numba.njit(cache=True, fastmath=FAST)
def _plane_step(left, gradient, samples, y, x, r, weights, ml, left_var, a):
    """One Gauss-Newton step (t, a, b) of the plane of slope ``a`` along the rows so far: the
    right window centred and scaled to the left one's weighted deviation, the residual
    e = left - right, the symmetric row gradient g (the left one divided by 1 + a, as the
    plane stretches the right image's rows by that), and the weighted least squares of e
    against g (1, x' - x, y' - y), solved by Cramer's rule (NaN where degenerate or where
    no data entered the sums)."""
    k = 2 * r + 1
    _, mv, right_var = _moments(samples[0], weights)
    if not (left_var > 1e-8 and right_var > 1e-8):
        return np.nan, np.nan, np.nan
    scale = np.sqrt(left_var / right_var)
    n00 = n01 = n02 = n11 = n12 = n22 = r0 = r1 = r2 = 0.0
    for i in range(k):
        for j in range(k):
            e = (left[y + i - r, x + j - r] - ml) - scale * (samples[0, i, j] - mv)
            g = 0.5 * (gradient[y + i - r, x + j - r] / (1.0 + a) + scale * samples[1, i, j])
            cg, p, q = weights[i, j] * g, float(j - r), float(i - r)
            n00 += cg * g
            n01 += cg * g * p
            n02 += cg * g * q
            n11 += cg * g * p * p
            n12 += cg * g * p * q
            n22 += cg * g * q * q
            r0 += cg * e
            r1 += cg * e * p
            r2 += cg * e * q
    c00, c01, c02 = n11 * n22 - n12 * n12, n02 * n12 - n01 * n22, n01 * n12 - n02 * n11
    det = n00 * c00 + n01 * c01 + n02 * c02
    if not (det > 1e-12 * n00 * n00 * n00):  # False for NaN
        return np.nan, np.nan, np.nan
    c11, c12, c22 = n00 * n22 - n02 * n02, n01 * n02 - n00 * n12, n00 * n11 - n01 * n01
    return (
        (c00 * r0 + c01 * r1 + c02 * r2) / det,
        (c01 * r0 + c11 * r1 + c12 * r2) / det,
        (c02 * r0 + c12 * r1 + c22 * r2) / det,
    )
