"""The paper benchmark's variants table (pipeline.bench.paper): its first variant is the
pipeline's default, and its rows follow B/H."""

from __future__ import annotations

from pipeline.bench.paper import VARIANTS, variant_table
from pipeline.stages.stereo import PARAMETERS


def _region(name: str, b_over_h: float, void: float) -> dict:
    return {
        "name": name,
        "geometry": {"b_over_h": b_over_h},
        "void_fraction": void,
        "void_fraction_high": void > 0.2,
        "void_causes": {"void_fraction_stereo": void / 2, "void_fraction_shadow": void / 2},
        "has_nac_validation": True,
        "reference_dtm": "nac.tif",
        "native": {"nmad": 0.4, "rmse": 0.5},
        "total_seconds": 20.0,
    }


def test_the_first_variant_is_the_default_and_rows_follow_b_over_h():
    defaults = {parameter.name: parameter.default for parameter in PARAMETERS}
    assert VARIANTS[0] == (defaults["matcher"], defaults["alignment"])
    reports = {
        variant: {
            "regions": [
                _region(f"region5-{'-'.join(variant)}", 1.16, 0.2 + 0.01 * k),
                _region(f"region2-{'-'.join(variant)}", 0.41, 0.01),
            ]
        }
        for k, variant in enumerate(VARIANTS)
    }
    rows = variant_table(reports)
    assert len(rows) == 2 * len(VARIANTS)
    assert [r["region"] for r in rows] == ["region2"] * len(VARIANTS) + ["region5"] * len(VARIANTS)
    first = next(r for r in rows if (r["matcher"], r["alignment"]) == VARIANTS[1])
    assert first["region"] == "region2" and first["stereo_void_fraction"] == 0.005
