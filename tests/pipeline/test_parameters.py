"""The parameter model: one declaration per stage parameter, resolved specs, stage keys of
resolved values, and the published JSON Schema."""

from __future__ import annotations

import json
import math

import pytest

from pipeline.parameters import Parameter, ParameterError, json_schema, markdown_table, resolve
from pipeline.pipelines.stereo import PARAMETERS, STAGES, validate_spec
from pipeline.stage import declared, stage_key
from pipeline.stages import grid, stereo
from tests.conftest import PDS4_FIXTURE

BASE = {"left": str(PDS4_FIXTURE), "right": str(PDS4_FIXTURE), "left_window": [0, 0, 64, 64]}


def test_zero_is_a_value_not_the_default():
    """min_ncc 0 used to become 0.7 (``spec.get(k) or DEFAULT``)."""
    assert validate_spec({**BASE, "min_ncc": 0})["min_ncc"] == 0
    assert validate_spec({**BASE, "shadow_fraction": 0.0})["shadow_fraction"] == 0.0
    assert validate_spec(BASE)["min_ncc"] == stereo.MIN_NCC


def test_null_means_the_default():
    """An explicit null used to pass validation and raise a TypeError in the stage."""
    spec = validate_spec(
        {**BASE, "speckle_px": None, "max_tie_points": None, "geolocation_tolerance_m": None}
    )
    assert (spec["speckle_px"], spec["max_tie_points"], spec["geolocation_tolerance_m"]) == (
        100,
        1000,
        3000.0,
    )


def test_the_resolved_spec_is_complete():
    spec = validate_spec(BASE)
    assert set(p.name for p in PARAMETERS) <= set(spec)
    assert spec["posting_m"] is None  # derived by the grid stage, as declared
    assert grid.PARAMETERS[0].derived == "the coarser GSD of the two images"


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("ncc_radius", -3, "ncc_radius must be at least 1 px, got -3"),
        ("ncc_radius", 2.5, "ncc_radius must be a whole number, got 2.5"),
        ("ncc_radius", True, "ncc_radius must be a whole number, got True"),
        ("posting_m", -1, "posting_m must be at least 0.01 m, got -1"),
        ("posting_m", math.nan, "posting_m must be a finite number, got nan"),
        ("ground_height_m", math.inf, "ground_height_m must be a finite number, got inf"),
        ("matcher", "census", "matcher must be one of ncc, mgm, sgbm, got 'census'"),
        ("min_ncc", 1.5, "min_ncc must be at most 1, got 1.5"),
        ("align_repass", "yes", "align_repass must be true or false, got 'yes'"),
        ("transects", "north", "transects must be a GeoJSON object or a list of them"),
        ("stages", "crop..nowhere", "unknown stage 'nowhere'"),
    ],
)
def test_bad_values_name_their_field(name, value, message):
    with pytest.raises(ParameterError, match=message) as caught:
        validate_spec({**BASE, name: value})
    assert caught.value.field == name


def test_an_error_never_quotes_a_huge_input():
    with pytest.raises(ParameterError) as caught:
        validate_spec({**BASE, "matcher": "x" * 1_000_000})
    assert len(str(caught.value)) < 120


def test_unknown_and_missing_entries_name_their_field():
    with pytest.raises(ParameterError, match="unknown job parameter") as caught:
        validate_spec({**BASE, "colour": "red"})
    assert caught.value.field == "colour"
    with pytest.raises(ParameterError, match="left_window is required") as caught:
        validate_spec({k: v for k, v in BASE.items() if k != "left_window"})
    assert caught.value.field == "left_window"


def test_a_changed_default_changes_the_stage_key():
    """The key hashes resolved values: a new code default re-runs the stage on resume."""
    stage = next(s for s in STAGES if s.name == "stereo")
    before = stage_key(stage, validate_spec(BASE), {})
    changed = tuple(
        Parameter(
            p.name,
            p.type,
            0.5 if p.name == "min_ncc" else p.default,
            p.description,
            p.unit,
            p.minimum,
            p.above,
            p.maximum,
            p.choices,
        )
        for p in stage.settings
    )
    resolved = resolve(changed, BASE)
    assert stage_key(stage, resolved, {}) != before
    assert stage_key(stage, validate_spec({**BASE, "min_ncc": None}), {}) == before


def test_parameters_that_do_not_change_the_output_stay_out_of_the_key():
    crop = STAGES[0]
    assert "left_window" in crop.parameters and "geolocation_tolerance_m" in crop.parameters
    assert "stages" not in {name for s in STAGES for name in s.parameters}


def test_each_parameter_is_declared_once():
    names = [p.name for p in PARAMETERS]
    assert len(names) == len(set(names))
    with pytest.raises(ValueError, match="declared twice"):
        twin = Parameter("ncc_radius", "integer", 4, "again")
        declared([STAGES[3], type(STAGES[3])("x", "x", (), STAGES[3].function, (twin,))])


def test_declarations_check_their_own_defaults():
    with pytest.raises(ParameterError, match="must be at least 1"):
        Parameter("n", "integer", 0, "count", minimum=1)
    with pytest.raises(ValueError, match="needs ``derived``"):
        Parameter("n", "number", None, "count")


def test_json_schema_publishes_every_declaration():
    schema = json_schema(stereo.PARAMETERS)
    assert schema["additionalProperties"] is False
    matcher = schema["properties"]["matcher"]
    assert matcher["enum"] == ["ncc", "mgm", "sgbm"] and matcher["default"] == "ncc"
    assert matcher["x-advanced"] is False
    radius = schema["properties"]["ncc_radius"]
    assert (radius["type"], radius["minimum"], radius["maximum"], radius["x-unit"]) == (
        "integer",
        1,
        15,
        "px",
    )
    json.dumps(schema, allow_nan=False)


def test_the_readme_table_is_the_declarations():
    table = markdown_table(PARAMETERS)
    assert table.count("\n") == len(PARAMETERS) + 1
    assert (
        "| `posting_m` | number | the coarser GSD of the two images | m | >= 0.01, <= 100 |"
        in table
    )


def test_the_readme_holds_the_current_table():
    from importlib import util

    from tests.conftest import REPO_ROOT

    loader = util.spec_from_file_location(
        "parameter_table", REPO_ROOT / "scripts/parameter_table.py"
    )
    module = util.module_from_spec(loader)
    loader.loader.exec_module(module)
    text = (REPO_ROOT / "README.md").read_text()
    assert module.with_table(text) == text, "run: python scripts/parameter_table.py"
