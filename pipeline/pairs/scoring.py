"""Filters, score and risk flags of stereo pair candidates (docs/architecture.md, Layers).

``PairCriteria`` holds the thresholds (defaults from the source study: overlap at least
30 %, B/H within 0.2..1.2 as hard limits and 0.3..0.9 recommended; similar sun incidence
and azimuth; a time window). A pair is a candidate when it passes every hard limit,
recommended when its B/H is also in the recommended range. Its score (0 to 1) is a
weighted sum of named terms. ``score_columns`` computes these for arrays of pairs (the
catalog's table); ``explain`` gives one pair's terms with value, contribution and a
one-line reason, its rejections and risk flags, from the same term and limit functions.
Scoring reads the figures only, so a change of criteria rescores without new geometry.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from types import SimpleNamespace
from typing import Any

import numpy as np

from pipeline.errors import OhrcError


@dataclass(frozen=True)
class PairCriteria:
    """Thresholds of the pair filters and flags (fractions, degrees, days, ratios)."""

    min_overlap: float = 0.30
    b_over_h_min: float = 0.2
    b_over_h_max: float = 1.2
    recommended_b_over_h_min: float = 0.3
    recommended_b_over_h_max: float = 0.9
    max_incidence_diff_deg: float = 15.0
    max_sun_azimuth_diff_deg: float = 30.0
    max_time_gap_days: float = 365.0
    min_sun_elevation_deg: float = 5.0  # flag: long shadows below it
    max_gsd_ratio: float = 1.5  # flag: large scale difference above it

    def __post_init__(self) -> None:
        problems = [
            f"{f.name} must be a finite number >= 0, got {getattr(self, f.name)!r}"
            for f in fields(self)
            if not _non_negative(getattr(self, f.name))
        ]
        if not problems and not (
            self.b_over_h_min
            <= self.recommended_b_over_h_min
            <= self.recommended_b_over_h_max
            <= self.b_over_h_max
        ):
            problems.append(
                "B/H limits must satisfy b_over_h_min <= recommended_b_over_h_min "
                "<= recommended_b_over_h_max <= b_over_h_max"
            )
        if not problems and self.min_overlap > 1:
            problems.append(f"min_overlap is a fraction 0..1, got {self.min_overlap}")
        if problems:
            raise OhrcError("pair criteria: " + "; ".join(problems))

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> PairCriteria:
        """Criteria from a mapping of some fields (the rest default); unknown names raise."""
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise OhrcError(
                f"pair criteria: unknown field(s) {', '.join(unknown)}; known: "
                + ", ".join(f.name for f in fields(cls))
            )
        return cls(**values)


def _non_negative(value: Any) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value >= 0


DEFAULT_CRITERIA = PairCriteria()
SCORED_FIELDS = (
    "geometry_source",
    "overlap_fraction",
    "b_over_h",
    "b_over_h_error",
    "convergence_error_deg",
    "expected_precision_m",
    "incidence_diff_deg",
    "sun_azimuth_diff_deg",
    "sun_elevation_min_deg",
    "time_gap_hours",
    "orbit_gap",
    "gsd1_m",
    "gsd2_m",
    "gsd_ratio",
)
"""The pair figures scoring reads (unknown sun figures are NaN)."""
TIME_SCALE_DAYS = 30.0
"""e-folding time of the time-gap term (about a lunation: the same illumination again)."""

Figures = Any  # an object with the SCORED_FIELDS as attributes: floats, or arrays of pairs
Value = Callable[[Figures, PairCriteria], Any]
Reason = Callable[[Figures, PairCriteria], str]


def _b_over_h_value(f: Figures, c: PairCriteria) -> Any:
    """1 inside the recommended range, falling linearly to 0 at the hard limits."""
    return np.interp(
        f.b_over_h,
        [c.b_over_h_min, c.recommended_b_over_h_min, c.recommended_b_over_h_max, c.b_over_h_max],
        [0.0, 1.0, 1.0, 0.0],
        left=0.0,
        right=0.0,
    )


def _b_over_h_reason(f: Figures, c: PairCriteria) -> str:
    bh, low, high = f.b_over_h, c.recommended_b_over_h_min, c.recommended_b_over_h_max
    if not c.b_over_h_min <= bh <= c.b_over_h_max:
        return f"B/H {bh:.2f} outside the limits {c.b_over_h_min:g}-{c.b_over_h_max:g}"
    if bh < low:
        return (
            f"B/H {bh:.2f} below the recommended {low:g}: weak height precision "
            f"({f.expected_precision_m:.2f} m expected)"
        )
    if bh > high:
        return f"B/H {bh:.2f} above the recommended {high:g}: occlusions leave voids"
    return f"B/H {bh:.2f} inside the recommended {low:g}-{high:g}"


def _similarity(difference: Any, limit: float) -> Any:
    """1 for equal sun angles, falling linearly to 0 at ``limit`` degrees; 0.5 unknown."""
    with np.errstate(invalid="ignore", divide="ignore"):
        value = np.clip(1.0 - np.asarray(difference, float) / max(limit, 1e-9), 0.0, 1.0)
    return np.where(np.isnan(value), 0.5, value)


def _sun_reason(difference: float, limit: float, what: str, outcomes: tuple[str, str, str]) -> str:
    """``outcomes`` name the effect within a third of the limit, within it, beyond it."""
    if math.isnan(difference):
        return f"{what} unknown: a label lacks the sun angles"
    outcome = outcomes[0] if difference <= limit / 3 else outcomes[1 if difference <= limit else 2]
    return f"{what} differs by {difference:.0f} deg: {outcome}"


def _incidence_reason(f: Figures, c: PairCriteria) -> str:
    return _sun_reason(
        f.incidence_diff_deg,
        c.max_incidence_diff_deg,
        "sun incidence",
        ("similar shading", "shading differs", "shading will not match"),
    )


def _azimuth_reason(f: Figures, c: PairCriteria) -> str:
    return _sun_reason(
        f.sun_azimuth_diff_deg,
        c.max_sun_azimuth_diff_deg,
        "sun azimuth",
        ("shadows match", "shadows partly differ", "shadows will not match"),
    )


def _time_reason(f: Figures, c: PairCriteria) -> str:
    orbits = f"{f.orbit_gap} orbit{'s' if f.orbit_gap != 1 else ''}"
    if f.time_gap_hours < 24.0:
        return f"{f.time_gap_hours:.1f} h apart ({orbits}): near-consecutive passes"
    days = f.time_gap_hours / 24.0
    window = c.max_time_gap_days
    beyond = f", beyond the {window:g}-day window" if days > window else ""
    return f"{days:.0f} days apart ({orbits}){beyond}"


TERMS: dict[str, tuple[float, Value, Reason]] = {
    "b_over_h": (0.35, _b_over_h_value, _b_over_h_reason),
    "overlap": (
        0.20,
        lambda f, c: np.minimum(1.0, f.overlap_fraction),
        lambda f, c: (
            f"footprints overlap by {100 * f.overlap_fraction:.0f} % of the "
            f"smaller one (minimum {100 * c.min_overlap:.0f} %)"
        ),
    ),
    "sun_incidence": (
        0.15,
        lambda f, c: _similarity(f.incidence_diff_deg, c.max_incidence_diff_deg),
        _incidence_reason,
    ),
    "sun_azimuth": (
        0.15,
        lambda f, c: _similarity(f.sun_azimuth_diff_deg, c.max_sun_azimuth_diff_deg),
        _azimuth_reason,
    ),
    "time_gap": (
        0.10,
        lambda f, c: np.exp(-f.time_gap_hours / 24.0 / TIME_SCALE_DAYS),
        _time_reason,
    ),
    "gsd_ratio": (
        0.05,
        lambda f, c: 1.0 / f.gsd_ratio,
        lambda f, c: f"GSD {f.gsd1_m:.2f} and {f.gsd2_m:.2f} m (ratio {f.gsd_ratio:.2f})",
    ),
}
"""The score's terms: name -> (weight, value 0..1, reason). The weights add up to 1."""

LIMITS: tuple[tuple[Value, Reason], ...] = (
    (
        lambda f, c: f.overlap_fraction < c.min_overlap,
        lambda f, c: (
            f"overlap {100 * f.overlap_fraction:.0f} % below the minimum "
            f"{100 * c.min_overlap:.0f} %"
        ),
    ),
    (
        lambda f, c: (f.b_over_h < c.b_over_h_min) | (f.b_over_h > c.b_over_h_max),
        lambda f, c: f"B/H {f.b_over_h:.2f} outside {c.b_over_h_min:g}-{c.b_over_h_max:g}",
    ),
    (
        lambda f, c: f.incidence_diff_deg > c.max_incidence_diff_deg,
        lambda f, c: (
            f"sun incidence differs by {f.incidence_diff_deg:.0f} deg "
            f"(at most {c.max_incidence_diff_deg:g})"
        ),
    ),
    (
        lambda f, c: f.sun_azimuth_diff_deg > c.max_sun_azimuth_diff_deg,
        lambda f, c: (
            f"sun azimuth differs by {f.sun_azimuth_diff_deg:.0f} deg "
            f"(at most {c.max_sun_azimuth_diff_deg:g})"
        ),
    ),
    (
        lambda f, c: f.time_gap_hours / 24.0 > c.max_time_gap_days,
        lambda f, c: f"{f.time_gap_hours / 24.0:.0f} days apart (at most {c.max_time_gap_days:g})",
    ),
)
"""Hard criteria: (fails, sentence). Unknown (NaN) sun figures never fail."""

FLAGS: tuple[tuple[Value, Reason], ...] = (
    (
        lambda f, c: f.b_over_h > c.recommended_b_over_h_max,
        lambda f, c: (
            f"B/H {f.b_over_h:.2f} above {c.recommended_b_over_h_max:g}: "
            "high void fraction expected"
        ),
    ),
    (
        lambda f, c: f.b_over_h < c.recommended_b_over_h_min,
        lambda f, c: (
            f"B/H {f.b_over_h:.2f} below {c.recommended_b_over_h_min:g}: weak height precision"
        ),
    ),
    (
        lambda f, c: f.sun_elevation_min_deg < c.min_sun_elevation_deg,
        lambda f, c: f"sun elevation {f.sun_elevation_min_deg:.1f} deg: long shadows",
    ),
    (
        lambda f, c: f.gsd_ratio > c.max_gsd_ratio,
        lambda f, c: f"GSD ratio {f.gsd_ratio:.2f}: large scale difference between the images",
    ),
    (
        lambda f, c: f.geometry_source == "label",
        lambda f, c: (
            f"label-only geometry: B/H within about +/-{f.b_over_h_error:.2f}, "
            f"convergence +/-{f.convergence_error_deg:.1f} deg"
        ),
    ),
)
"""Risks worth a warning: (applies, sentence)."""


def score_columns(
    columns: Mapping[str, np.ndarray], criteria: PairCriteria | None = None
) -> dict[str, np.ndarray]:
    """``score``, ``candidate`` and ``recommended`` arrays of pairs given as columns of the
    ``SCORED_FIELDS`` (unknown sun figures NaN)."""
    c = criteria or DEFAULT_CRITERIA
    f = SimpleNamespace(**{name: np.asarray(columns[name]) for name in SCORED_FIELDS})
    score = sum(weight * value(f, c) for weight, value, _ in TERMS.values())
    failed = np.zeros(len(f.b_over_h), bool)
    for fails, _ in LIMITS:
        failed |= fails(f, c)
    recommended = (
        ~failed
        & (f.b_over_h >= c.recommended_b_over_h_min)
        & (f.b_over_h <= c.recommended_b_over_h_max)
    )
    return {"score": np.asarray(score, float), "candidate": ~failed, "recommended": recommended}


@dataclass(frozen=True)
class ScoreTerm:
    """One named part of the score: value 0..1, weight, contribution = weight x value."""

    name: str
    value: float
    weight: float
    contribution: float
    reason: str


@dataclass(frozen=True)
class PairScore:
    """The verdict on one pair under some criteria, with its explanation."""

    score: float
    candidate: bool
    recommended: bool
    terms: list[ScoreTerm]
    flags: list[str]
    rejections: list[str]


def explain(figures: Any, criteria: PairCriteria | None = None) -> PairScore:
    """Score, terms (with reasons), rejections and flags of one pair: any object with the
    ``SCORED_FIELDS`` as attributes (a ``PairFigures``, a catalog row); None is unknown."""
    c = criteria or DEFAULT_CRITERIA
    f = _scalars(figures)
    terms = []
    for name, (weight, value, reason) in TERMS.items():
        v = float(value(f, c))
        terms.append(ScoreTerm(name, v, weight, weight * v, reason(f, c)))
    rejections = [sentence(f, c) for fails, sentence in LIMITS if fails(f, c)]
    recommended = (
        not rejections and c.recommended_b_over_h_min <= f.b_over_h <= c.recommended_b_over_h_max
    )
    return PairScore(
        sum(t.contribution for t in terms),
        not rejections,
        recommended,
        terms,
        risk_flags(figures, c),
        rejections,
    )


def risk_flags(figures: Any, criteria: PairCriteria | None = None) -> list[str]:
    """The risk flags of one pair (as for ``explain``), one sentence each."""
    c = criteria or DEFAULT_CRITERIA
    f = _scalars(figures)
    return [sentence(f, c) for applies, sentence in FLAGS if applies(f, c)]


def _scalars(figures: Any) -> SimpleNamespace:
    """The ``SCORED_FIELDS`` of one pair, None as NaN."""
    return SimpleNamespace(**{name: _known(getattr(figures, name)) for name in SCORED_FIELDS})


def _known(value: Any) -> Any:
    return math.nan if value is None else value
