"""One declaration per stage parameter (docs/architecture.md, "Parameters").

Each stage module declares the parameters it reads beside its code (``PARAMETERS``): name,
type, default, range or choices, unit, a one-line description, whether it changes the
stage's output, whether the job form folds it away. ``resolve`` turns a job spec into
complete values (defaults filled in, types and ranges checked); an explicit ``null`` means
the default. A default of None means the stage derives the value from its inputs, as
``derived`` states. The stage keys hash the resolved values, so a changed default re-runs
the stage on resume. ``json_schema`` publishes the declarations (``GET /api/stages``), from
which the web job form and the README's parameter table are generated.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from pipeline.errors import OhrcError

TYPES = ("number", "integer", "boolean", "string", "geojson")


class ParameterError(OhrcError):
    """A spec entry is wrong: ``field`` names it, the message says what to fix."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class Parameter:
    """One job parameter of a stage. ``minimum``/``maximum`` are inclusive bounds,
    ``above`` an exclusive lower bound; ``choices`` the allowed strings."""

    name: str
    type: str
    default: Any
    description: str
    unit: str | None = None
    minimum: float | None = None
    above: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    affects_output: bool = True
    advanced: bool = True
    derived: str | None = None

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"parameter {self.name}: type {self.type!r} is not one of {TYPES}")
        if self.default is None and self.derived is None and self.type != "geojson":
            raise ValueError(f"parameter {self.name}: a None default needs ``derived``")
        if self.default is not None:
            self.check(self.default)

    def check(self, value: Any) -> Any:
        """``value`` if it is of this parameter's type and range; ParameterError otherwise."""
        checked = _CHECKS[self.type](self, value)
        if self.type in ("number", "integer"):
            self._check_range(checked)
        if self.choices is not None and checked not in self.choices:
            raise _error(self, f"must be one of {', '.join(self.choices)}, got {_short(value)}")
        return checked

    def _check_range(self, value: float) -> None:
        unit = f" {self.unit}" if self.unit else ""
        if self.minimum is not None and value < self.minimum:
            raise _error(self, f"must be at least {self.minimum:g}{unit}, got {value:g}")
        if self.above is not None and value <= self.above:
            raise _error(self, f"must be above {self.above:g}{unit}, got {value:g}")
        if self.maximum is not None and value > self.maximum:
            raise _error(self, f"must be at most {self.maximum:g}{unit}, got {value:g}")

    def schema(self) -> dict[str, Any]:
        """This parameter as a JSON Schema property (extensions prefixed ``x-``)."""
        kinds: dict[str, dict[str, Any]] = {
            "number": {"type": "number"},
            "integer": {"type": "integer"},
            "boolean": {"type": "boolean"},
            "string": {"type": "string"},
            "geojson": {"type": ["object", "array"]},
        }
        kind = kinds[self.type]
        schema: dict[str, Any] = {
            **kind,
            "title": self.name,
            "description": self.description,
            "default": self.default,
            "x-advanced": self.advanced,
            "x-affects-output": self.affects_output,
        }
        for key, value in (
            ("minimum", self.minimum),
            ("exclusiveMinimum", self.above),
            ("maximum", self.maximum),
            ("x-unit", self.unit),
            ("x-derived", self.derived),
        ):
            if value is not None:
                schema[key] = value
        if self.choices is not None:
            schema["enum"] = list(self.choices)
        return schema


def _error(parameter: Parameter, text: str) -> ParameterError:
    """The error of a bad value: "<name> <text>"."""
    return ParameterError(parameter.name, f"{parameter.name} {text}")


def _number(parameter: Parameter, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _error(parameter, f"must be a number, got {_short(value)}")
    if not math.isfinite(float(value)):
        raise _error(parameter, f"must be a finite number, got {_short(value)}")
    return value


def _integer(parameter: Parameter, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _error(parameter, f"must be a whole number, got {_short(value)}")
    return value


def _boolean(parameter: Parameter, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _error(parameter, f"must be true or false, got {_short(value)}")
    return value


def _string(parameter: Parameter, value: Any) -> str:
    if not isinstance(value, str):
        raise _error(parameter, f"must be text, got {_short(value)}")
    return value


def _geojson(parameter: Parameter, value: Any) -> dict | list:
    if not isinstance(value, (dict, list)):
        raise _error(parameter, f"must be a GeoJSON object or a list of them, got {_short(value)}")
    return value


_CHECKS: dict[str, Callable[[Parameter, Any], Any]] = {
    "number": _number,
    "integer": _integer,
    "boolean": _boolean,
    "string": _string,
    "geojson": _geojson,
}


def _short(value: Any) -> str:
    """The value as the message quotes it: at most 40 characters, never the whole input."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def resolve(parameters: Iterable[Parameter], spec: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``spec`` with every declared parameter checked or set to its default
    (``null`` or absent means the default). Entries that are not parameters are kept."""
    out = dict(spec)
    for parameter in parameters:
        value = spec.get(parameter.name)
        out[parameter.name] = parameter.default if value is None else parameter.check(value)
    return out


def json_schema(parameters: Iterable[Parameter]) -> dict[str, Any]:
    """The parameters as one JSON Schema object (every property optional)."""
    return {
        "type": "object",
        "additionalProperties": False,
        "properties": {p.name: p.schema() for p in parameters},
    }


def markdown_table(parameters: Iterable[Parameter]) -> str:
    """The README's parameter table: name, type, default, unit, range, description."""
    rows = [
        "| parameter | type | default | unit | range | description |",
        "|---|---|---|---|---|---|",
    ]
    for p in parameters:
        default = p.derived if p.default is None and p.derived else _cell(p.default)
        rows.append(
            f"| `{p.name}` | {p.type} | {default} | {p.unit or ''} | {_range(p)} | "
            f"{p.description} |"
        )
    return "\n".join(rows)


def _cell(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"`{value}`"


def _range(p: Parameter) -> str:
    if p.choices:
        return ", ".join(p.choices)
    low = (
        f">= {p.minimum:g}"
        if p.minimum is not None
        else f"> {p.above:g}"
        if p.above is not None
        else ""
    )
    high = f"<= {p.maximum:g}" if p.maximum is not None else ""
    return ", ".join(part for part in (low, high) if part)
