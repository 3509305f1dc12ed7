"""Stage bundle: adjust both cameras and the tie points' ground positions together.

Unknowns: per image an ``Adjustment`` (position offset and rotation, optionally drifting
linearly in time), per tie point its body-fixed position. Residuals: reprojection errors
(px) under a Cauchy loss of scale ~0.5 px, and priors that keep each camera near its
supplied state. Solved by scipy's trust-region least squares with a sparse analytic
Jacobian (the cameras' image partials, ``LinescanCamera.image_partials``), then tie points
whose reprojection error is an outlier are dropped and the solve repeated.

Optional height constraint from the reference DTM (spec ``bundle_dtm_constraint`` with a
``reference_dtm``): one more residual per tie point, (h - H) / sigma, h its height above
the 1737.4 km sphere and H the DTM's height bilinearly sampled under it, sigma the spec's
``bundle_dtm_sigma_m`` (default 2 m). It plays the part of 1 px of reprojection error and
shares the robust loss, so tie points on DTM artefacts or voids' edges do not pull the
solution; points outside the DTM or on its voids get no such residual. Relative camera
geometry comes from the images; the DTM fixes the heights, which the supplied cameras can
have wrong by tens of metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio
from pyproj import Transformer
from rasterio.errors import WindowError
from rasterio.windows import Window, from_bounds
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix

from pipeline.camera import Adjustment, LinescanCamera
from pipeline.camera.surface import MOON_LONLAT, DemSurface
from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import DtmError, GeometryError, OhrcError
from pipeline.fileio import save_arrays, write_json
from pipeline.formats.product import open_side
from pipeline.geometry.geodesy import xyz_to_lonlat
from pipeline.geometry.rays import midpoint
from pipeline.parameters import Parameter
from pipeline.stage import StageContext

PRIOR_SIGMAS = np.array([1000.0] * 3 + [10.0] * 3 + [1e-3] * 3 + [1e-5] * 3)
"""Prior standard deviations of the 12 adjustment parameters (m, m/s, rad, rad/s)."""
UNIT = np.array([1.0] * 6 + [1e-5] * 3 + [1e-7] * 3)
"""Unknowns are solved in these units (about a metre on the ground each, from ~100 km), so
that the trust region's steps are alike for every unknown."""
LOSS_SCALE_PX = 0.5
OUTLIER_PASSES = 1
MAX_POINTS = 400
"""Tie points used in the adjustment (a spatially even subset of the matches)."""
MIN_OUTLIER_PX = 1.0
FTOL = 1e-4
"""A solve ends when an iteration lowers the cost by less than this fraction: the datum is
held only by the weak priors, along which the cost keeps falling by tiny amounts."""
DTM_SIGMA_M = 2.0
"""Default standard deviation of the tie points' heights about the reference DTM (m)."""
DTM_MARGIN_M = 3000.0
"""How far beyond the tie points (m, for geolocation errors) the DTM window reaches."""
PARAMETERS = (
    Parameter(
        "bundle_drift",
        "boolean",
        False,
        "solve a linear drift in time of each image's position and rotation corrections",
    ),
    Parameter(
        "bundle_max_points",
        "integer",
        MAX_POINTS,
        "tie points used by the bundle adjustment, evenly spread",
        minimum=8,
        maximum=100000,
    ),
    Parameter(
        "bundle_dtm_constraint",
        "boolean",
        False,
        "hold the tie points' heights to the reference DTM (needs reference_dtm)",
    ),
    Parameter(
        "bundle_dtm_sigma_m",
        "number",
        DTM_SIGMA_M,
        "standard deviation of the tie points' heights about the reference DTM",
        unit="m",
        above=0,
        maximum=1000,
    ),
)


def run(context: StageContext) -> dict:
    spec = context.spec
    cameras = [open_side(spec, name).camera for name in ("left", "right")]
    ties = np.load(context.inputs["match"] / "tiepoints.npz")
    subset = _even_subset(ties["left"], spec["bundle_max_points"])
    observations = [ties["left"][subset], ties["right"][subset]]
    drift = spec["bundle_drift"]
    points = initial_points(cameras, observations)
    before = reprojection_errors(cameras, points, observations)
    heights = dtm_heights(spec, points)
    keep = np.ones(len(points), bool)
    vectors = [np.zeros(12), np.zeros(12)]
    for attempt in range(OUTLIER_PASSES + 1):
        context.check_cancelled()
        losses = ("linear", "cauchy") if attempt == 0 else ("cauchy",)
        vectors, points[keep] = solve(
            cameras,
            [o[keep] for o in observations],
            points[keep],
            vectors,
            drift,
            losses,
            heights.subset(keep) if heights else None,
        )
        adjusted = [c.with_adjustment(Adjustment.from_vector(v)) for c, v in zip(cameras, vectors)]
        errors = reprojection_errors(adjusted, points, observations)
        if attempt < OUTLIER_PASSES:
            keep &= _inliers(errors, keep)
        context.report((attempt + 1) / (OUTLIER_PASSES + 1))
    if keep.sum() < 8:
        raise OhrcError(f"bundle adjustment kept only {int(keep.sum())} tie points")
    write_json(
        {"left": vectors[0].tolist(), "right": vectors[1].tolist()},
        context.out / "adjustments.json",
    )
    save_arrays(
        context.out / "tiepoints.npz",
        left=observations[0][keep],
        right=observations[1][keep],
        ground=points[keep],
    )
    return {
        "tie_points": int(keep.sum()),
        "removed_outliers": int((~keep).sum()),
        "reprojection_rmse_before_px": _rms(before),
        "reprojection_rmse_after_px": _rms(errors[keep]),
        "drift": drift,
        **(heights.figures(points[keep], keep) if heights else {"dtm_constraint": False}),
        "left_adjustment": vectors[0].tolist(),
        "right_adjustment": vectors[1].tolist(),
    }


def initial_points(cameras: list[LinescanCamera], observations: list[np.ndarray]) -> np.ndarray:
    """Ray-midpoint ground positions (N, 3) of the tie points with the given cameras."""
    rays = [camera.look_vectors(obs[:, 0], obs[:, 1]) for camera, obs in zip(cameras, observations)]
    points, _ = midpoint(rays[0][0], rays[0][1], rays[1][0], rays[1][1])
    return points


def reprojection_errors(
    cameras: list[LinescanCamera], points: np.ndarray, observations: list[np.ndarray]
) -> np.ndarray:
    """Per tie point, the larger of its two reprojection errors (px)."""
    norms = []
    for camera, obs in zip(cameras, observations):
        line, sample = camera.ground_to_image(points, initial_line=obs[:, 0])
        norms.append(np.hypot(line - obs[:, 0], sample - obs[:, 1]))
    return np.maximum(*norms)


def solve(
    cameras: list[LinescanCamera],
    observations: list[np.ndarray],
    points: np.ndarray,
    vectors: list[np.ndarray],
    drift: bool,
    losses: tuple[str, ...] = ("linear", "cauchy"),
    heights: DtmHeights | None = None,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Least-squares solves with each loss in turn, with the DTM height residuals when
    given; returns the 12-vectors and the points."""
    problem = Problem(cameras, observations, points.copy(), free_parameters(drift), heights)
    x0 = problem.start(vectors)
    # Plain least squares first: with every residual far beyond the Cauchy scale the robust
    # cost is too flat to descend; the robust solve then starts near the optimum.
    for loss in losses:
        x0 = least_squares(
            problem.residuals,
            x0,
            jac=problem.jacobian,
            loss=loss,
            f_scale=LOSS_SCALE_PX,
            method="trf",
            max_nfev=50,
            x_scale="jac",
            ftol=FTOL,
        ).x
    return problem.unpack(x0)


def free_parameters(drift: bool) -> np.ndarray:
    """Indices of the adjustment's 12-vector that are solved for."""
    return np.arange(12) if drift else np.r_[0:3, 6:9]


@dataclass(frozen=True)
class Problem:
    """The adjustment's least squares. Unknowns x: each image's ``free`` parameters in
    ``UNIT``, then each tie point's move (m) from ``origin`` (N, 3) body-fixed m. Residuals:
    image 0's line then sample errors (px, one per point), image 1's, the priors of image
    0's then 1's parameters, and the DTM heights' (one per point) when given."""

    cameras: list[LinescanCamera]
    observations: list[np.ndarray]
    origin: np.ndarray
    free: np.ndarray
    heights: DtmHeights | None = None
    _seen: list = field(default_factory=list, compare=False, repr=False)
    """The last unknowns ``_images`` was asked for and its answer (scipy asks for the
    Jacobian at the unknowns whose residuals it has just had)."""

    def start(self, vectors: list[np.ndarray]) -> np.ndarray:
        """The unknowns of the cameras' 12-vectors, the points at their origin."""
        return np.concatenate(
            [v[self.free] / UNIT[self.free] for v in vectors] + [np.zeros(self.origin.size)]
        )

    def unpack(self, x: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """The two 12-vectors and the points (N, 3) body-fixed m of unknowns ``x``."""
        n_cam, vectors = len(self.free), []
        for i in range(2):
            vector = np.zeros(12)
            vector[self.free] = x[i * n_cam : (i + 1) * n_cam] * UNIT[self.free]
            vectors.append(vector)
        return vectors, self.origin + x[2 * n_cam :].reshape(-1, 3)

    def _images(self, x: np.ndarray) -> list[tuple[LinescanCamera, np.ndarray, np.ndarray] | None]:
        """Per image, at unknowns ``x``: the adjusted camera and the (line, sample) of the
        points, None where the camera does not see them all."""
        if self._seen and np.array_equal(self._seen[0], x):
            return self._seen[1]
        vectors, points = self.unpack(x)
        images: list[tuple[LinescanCamera, np.ndarray, np.ndarray] | None] = []
        for camera, vector, obs in zip(self.cameras, vectors, self.observations):
            adjusted = camera.with_adjustment(Adjustment.from_vector(vector))
            try:
                images.append((adjusted, *adjusted.ground_to_image(points, initial_line=obs[:, 0])))
            except GeometryError:
                images.append(None)
        self._seen[:] = [x.copy(), images]
        return images

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """The residuals (px, or sigmas for the priors and heights) at unknowns ``x``."""
        vectors, points = self.unpack(x)
        parts = []
        for image, obs in zip(self._images(x), self.observations):
            line, sample = image[1:] if image else (np.full(len(points), 1e6),) * 2
            parts += [line - obs[:, 0], sample - obs[:, 1]]
        priors = [vector[self.free] / PRIOR_SIGMAS[self.free] for vector in vectors]
        heights = [self.heights.residuals(points)] if self.heights else []
        return np.concatenate(parts + priors + heights)

    def jacobian(self, x: np.ndarray) -> csr_matrix:
        """The residuals' derivatives by the unknowns: from the cameras' analytic image
        partials, the priors' constants, and the DTM heights' ``DtmHeights.slopes``."""
        _, points = self.unpack(x)
        n, n_cam, free = len(points), len(self.free), self.free
        point_cols = 2 * n_cam + 3 * np.arange(n)[:, None] + np.arange(3)
        entries: list[tuple[np.ndarray, ...]] = []

        def add(rows: np.ndarray, cols: np.ndarray, values: np.ndarray) -> None:
            entries.append(tuple(a.ravel() for a in np.broadcast_arrays(rows, cols, values)))

        for i, image in enumerate(self._images(x)):
            own = i * n_cam + np.arange(n_cam)
            add(4 * n + own, own, UNIT[free] / PRIOR_SIGMAS[free])
            if image is None:  # the residuals are constant there
                continue
            adjusted, line, _ = image
            by_ground, by_adjustment = adjusted.image_partials(points, line)
            for component in range(2):
                rows = ((2 * i + component) * n + np.arange(n))[:, None]
                add(rows, point_cols, by_ground[:, component])
                add(rows, own, by_adjustment[:, component, free] * UNIT[free])
        if self.heights:
            add(
                (4 * n + 2 * n_cam + np.arange(n))[:, None], point_cols, self.heights.slopes(points)
            )
        rows, cols, values = (np.concatenate(column) for column in zip(*entries))
        shape = (4 * n + 2 * n_cam + (n if self.heights else 0), 2 * n_cam + 3 * n)
        return coo_matrix((values, (rows, cols)), shape).tocsr()


@dataclass(frozen=True)
class DtmHeights:
    """The reference DTM's height constraint: a window of the DTM, the heights' standard
    deviation (m), and the tie points it applies to (a DTM height under their first
    position)."""

    surface: DemSurface
    sigma_m: float
    used: np.ndarray  # bool per tie point

    def subset(self, keep: np.ndarray) -> DtmHeights:
        """The constraint on the tie points ``keep`` selects."""
        return DtmHeights(self.surface, self.sigma_m, self.used[keep])

    def differences(self, points: np.ndarray) -> np.ndarray:
        """Height above the sphere minus the DTM height under each point (m); NaN where
        the constraint does not apply or the DTM has no height."""
        height = np.linalg.norm(points, axis=1) - MOON_RADIUS_M
        difference = height - self.surface.height_at_xyz(points)
        return np.where(self.used, difference, np.nan)

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """(h - H) / sigma per tie point, 0 where the constraint does not apply."""
        return np.nan_to_num(self.differences(points) / self.sigma_m)

    def slopes(self, points: np.ndarray) -> np.ndarray:
        """Derivatives (N, 3) per m of ``residuals`` by each point: the sphere's normal less
        the DTM's slope (central differences of 1 cm), over sigma; 0 where the constraint
        does not apply or a difference reaches a void."""
        normal = points / np.linalg.norm(points, axis=1, keepdims=True)
        slope = np.empty_like(points)
        for axis in range(3):
            step = np.eye(3)[axis] * 0.01
            ends = [self.surface.height_at_xyz(points + sign * step) for sign in (1, -1)]
            slope[:, axis] = (ends[0] - ends[1]) / 0.02
        out = (normal - slope) / self.sigma_m
        return np.where((self.used & np.isfinite(slope).all(axis=1))[:, None], out, 0.0)

    def figures(self, points: np.ndarray, keep: np.ndarray) -> dict:
        """The constraint's figures for the kept tie points at their adjusted positions."""
        difference = self.subset(keep).differences(points)
        difference = difference[np.isfinite(difference)]
        return {
            "dtm_constraint": True,
            "dtm_sigma_m": self.sigma_m,
            "dtm_tie_points": int(difference.size),
            "dtm_height_difference_median_m": float(np.median(difference)),
            "dtm_height_difference_rms_m": _rms(difference),
        }


def dtm_heights(spec: dict, points: np.ndarray) -> DtmHeights | None:
    """The DTM height constraint the spec asks for (``bundle_dtm_constraint``), on tie
    points at ``points`` (N, 3) body-fixed m; None when it is off."""
    if not spec.get("bundle_dtm_constraint"):
        return None
    if not spec.get("reference_dtm"):
        raise OhrcError("bundle_dtm_constraint needs a reference_dtm in the job spec")
    sigma = spec["bundle_dtm_sigma_m"]
    surface = dtm_window(spec["reference_dtm"], points, DTM_MARGIN_M)
    used = np.isfinite(surface.height_at_xyz(points))
    if used.sum() < 3:
        raise DtmError(
            f"{spec['reference_dtm']}: heights under only {int(used.sum())} of "
            f"{len(points)} tie points; use a reference DTM that covers the ROI, "
            "or set bundle_dtm_constraint to false"
        )
    return DtmHeights(surface, sigma, used)


def dtm_window(path: str | Path, points: np.ndarray, margin_m: float) -> DemSurface:
    """The part of a DTM around body-fixed points (N, 3) m, ``margin_m`` beyond them."""
    with rasterio.open(path) as src:
        if src.crs is None:
            raise DtmError(f"{path}: DTM has no CRS")
        lon, lat, _ = xyz_to_lonlat(points)
        to_map = Transformer.from_crs(MOON_LONLAT, src.crs.to_wkt(), always_xy=True)
        x, y = to_map.transform(lon, lat)
        window = (
            from_bounds(
                np.min(x) - margin_m,
                np.min(y) - margin_m,
                np.max(x) + margin_m,
                np.max(y) + margin_m,
                src.transform,
            )
            .round_offsets()
            .round_lengths()
        )
        try:
            window = window.intersection(Window(0, 0, src.width, src.height))
        except WindowError:
            raise DtmError(
                f"{path} does not cover the tie points (within {margin_m:.0f} m)"
            ) from None
    return DemSurface.from_raster(path, window)


def _even_subset(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of at most ``count`` points spread evenly (a farthest-point sampling)."""
    if len(points) <= count:
        return np.arange(len(points))
    chosen = [0]
    distance = np.linalg.norm(points - points[0], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(sorted(chosen))


def _inliers(errors: np.ndarray, keep: np.ndarray) -> np.ndarray:
    median = np.median(errors[keep])
    mad = 1.4826 * np.median(np.abs(errors[keep] - median))
    return errors <= max(MIN_OUTLIER_PX, median + 3 * mad)


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))
