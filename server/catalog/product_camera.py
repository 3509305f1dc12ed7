"""The camera a product is catalogued with (docs/cameras.md) and its geolocation check.

Where the camera comes from (``server.core.models.CAMERA_SOURCES``): the ISD beside the label
(``isd``); else, when ingest is given a ``CameraBuilder``, one built from SPICE kernels or
from the product's ``.oat`` file (``pipeline.camera.sources.build_camera``) and written to
``<data dir>/cameras/<product id>_isd.json`` (atomically: the archive may be read-only);
else none (``label``), with why in the camera's status and what was tried in its report.

A built camera, or the lack of one, is kept while it is current: its ISD file unchanged
(SHA-256), and no input it was not made from has appeared. A ``spice`` camera is kept; an
``oat`` camera, or none, is rebuilt when kernels other than those tried are given or when
the ``.oat`` file found differs (path, size, mtime) from the one tried. The inputs tried
are kept in the report under ``inputs``.

A valid camera of a product whose download has a longitude/latitude lattice is checked
against it (``pipeline.camera.geolocation``): the median and largest ground offset (metres) are
stored with the camera row; a lattice that cannot be read or used leaves them None and
says why in the report (``geolocation_error``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.camera import LinescanCamera, check_isd_matches_label, load_isd
from pipeline.camera.geolocation import check_geolocation, read_lattice
from pipeline.camera.isd_build import camera_path
from pipeline.camera.isd_writer import write_isd_json
from pipeline.camera.sources import build_camera
from pipeline.camera.spice_kernels import KernelSet, index_file
from pipeline.errors import CameraError, OhrcError
from pipeline.formats.label import ProductLabel
from server.catalog.checks import NO_CAMERA_FILE
from server.catalog.stamps import FileStamp
from server.core.file_access import (
    FileRefused,
    check_json_depth,
    check_kernel_files,
    check_kernel_folder,
)
from server.core.models import Camera

SOURCE_NAMES = {
    "isd": "ISD beside the label",
    "spice": "built from SPICE kernels",
    "oat": "built from the .oat orbit and attitude file",
    "label": "none: label geometry only",
}
"""What each camera source means, for reports."""


@dataclass(frozen=True)
class CameraBuilder:
    """How ingest builds the missing cameras: from ``kernels`` (None: from the products'
    ``.oat`` files only) into ``out_dir``, with the line time ``line_time`` ("label" or
    "span", ``pipeline.camera.isd_build.timing_from_label``)."""

    out_dir: Path
    kernels: KernelSet | None = None
    line_time: str = "label"

    @classmethod
    def open(
        cls, data_dir: Path, kernels: str | Path | None = None, roots: Sequence[Path] = ()
    ) -> CameraBuilder:
        """The builder of a data directory (ISDs in ``<data dir>/cameras``, the kernels'
        coverage index kept there); CameraError when ``kernels`` holds no kernel, or a
        kernel file leads outside the kernels' folder and ``roots``
        (``server.core.file_access``), checked before any kernel is read."""
        if not kernels:
            return cls(Path(data_dir) / "cameras", None)
        try:
            allowed = check_kernel_folder(kernels, roots)
            kernel_set = KernelSet.open(kernels, index_file(data_dir, kernels))
            check_kernel_files((kernel.path for kernel in kernel_set.kernels), allowed)
        except FileRefused as exc:
            raise CameraError(str(exc)) from None
        return cls(Path(data_dir) / "cameras", kernel_set)

    def inputs(self, ancillary: Mapping[str, str]) -> dict[str, Any]:
        """What a camera built now would be made from: the kernels folder and the ``.oat``
        file's [path, size, mtime_ns] (None for what is absent)."""
        oat = ancillary.get("oat")
        stamp = FileStamp.of(Path(oat), hash_content=False) if oat else None
        return {
            "kernels": str(self.kernels.root) if self.kernels else None,
            "oat": [oat, stamp.size, stamp.mtime_ns] if stamp else None,
        }


def camera_is_current(
    camera: Camera | None, ancillary: Mapping[str, str], builder: CameraBuilder | None
) -> bool:
    """Whether a product without an ISD beside its label keeps its catalogued ``camera``
    (module doc); False when it has none yet or its ISD beside the label is gone."""
    if camera is None or camera.source == "isd":
        return False
    if camera.source != "label" and not _isd_unchanged(camera):
        return False
    if builder is None or camera.source == "spice":
        return True
    tried = (camera.report or {}).get("inputs", {})
    now = builder.inputs(ancillary)
    return not any(
        now[name] is not None and now[name] != tried.get(name) for name in ("kernels", "oat")
    )


def _isd_unchanged(camera: Camera) -> bool:
    path = Path(camera.isd_path or "")
    return path.is_file() and FileStamp.of(path, hash_content=True).sha256 == camera.sha256


def catalogue_camera(
    camera: Camera,
    label: ProductLabel,
    isd_path: Path | None,
    isd: FileStamp | None,
    ancillary: Mapping[str, str],
    builder: CameraBuilder | None,
    keep: bool = False,
) -> None:
    """Fill a product's camera row: the ISD beside its label when there is one, else the
    built camera (or its absence) it holds when ``keep`` (the caller found it current for
    an unchanged label), else a camera built by ``builder`` (or none); then the
    geolocation check (module doc)."""
    if isd_path is not None and isd is not None:
        fill_camera(camera, isd_path, isd, label)
        camera.source, camera.report = "isd", None
    elif not keep:
        _build(camera, label, ancillary, builder)
    _check_geolocation(camera, ancillary)


def fill_camera(camera: Camera, isd_path: Path, stamp: FileStamp, label: ProductLabel) -> None:
    """Validate the ISD against the label and record it, valid or not."""
    camera.isd_path = str(isd_path)
    camera.sha256, camera.size, camera.mtime_ns = stamp.sha256, stamp.size, stamp.mtime_ns
    try:
        isd = load_checked_isd(isd_path)
        check_isd_matches_label(isd, label)
    except CameraError as exc:
        camera.model_name = camera.sensor_name = None
        camera.status = f"invalid: {exc}"
        return
    camera.model_name, camera.sensor_name = isd.model_name, isd.sensor_name
    camera.status = "ok"


def load_checked_isd(path: Path):
    """``load_isd`` of an ISD whose JSON nesting was checked first (``server.core.file_access``):
    one nested too deep is a CameraError for that file, not a RecursionError."""
    check_json_depth(path)
    try:
        return load_isd(path)
    except RecursionError:
        raise CameraError(f"{path}: JSON nested too deep: not an ISD") from None


def _build(
    camera: Camera, label: ProductLabel, ancillary: Mapping[str, str], builder: CameraBuilder | None
) -> None:
    """Build the camera into the builder's folder, or record why there is none."""
    if builder is None:
        _no_camera(camera, NO_CAMERA_FILE, {})
        return
    inputs = builder.inputs(ancillary)
    oat = ancillary.get("oat")
    try:
        built = build_camera(label, builder.kernels, Path(oat) if oat else None, builder.line_time)
    except CameraError as exc:
        _no_camera(camera, f"{NO_CAMERA_FILE}; {exc}", inputs)
        return
    path = camera_path(label, builder.out_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_isd_json(built.isd, path)
    fill_camera(camera, path, FileStamp.of(path, hash_content=True), label)
    camera.source, camera.report = built.source, {**built.report, "inputs": inputs}


def _no_camera(camera: Camera, reason: str, inputs: dict[str, Any]) -> None:
    camera.isd_path = camera.sha256 = camera.size = camera.mtime_ns = None
    camera.model_name = camera.sensor_name = None
    camera.source, camera.status, camera.report = "label", reason, {"inputs": inputs}


def _check_geolocation(camera: Camera, ancillary: Mapping[str, str]) -> None:
    """Compare a valid camera with the download's lattice, when it has one."""
    camera.geolocation_median_m = camera.geolocation_max_m = None
    camera.geolocation_points = None
    if camera.report and "geolocation_error" in camera.report:
        camera.report = {k: v for k, v in camera.report.items() if k != "geolocation_error"}
    lattice = ancillary.get("grid")
    if lattice is None or camera.status != "ok" or camera.isd_path is None:
        return
    try:
        found = check_geolocation(
            LinescanCamera(load_checked_isd(Path(camera.isd_path or ""))), read_lattice(lattice)
        )
    except OhrcError as exc:
        camera.report = {**(camera.report or {}), "geolocation_error": str(exc)}
        return
    camera.geolocation_median_m, camera.geolocation_max_m = found.median_m, found.max_m
    camera.geolocation_points = found.points


def camera_summary(camera: Camera) -> str:
    """One line for the ingest report: the camera's source and geolocation check."""
    parts = [SOURCE_NAMES.get(camera.source, camera.source)]
    report = camera.report or {}
    if "line_time_s" in report:
        parts.append(
            f"line time {report['line_time_s'] * 1e6:.1f} us ({report['line_time_source']})"
        )
    if camera.status != "ok":
        parts.append(camera.status)
    if camera.geolocation_points is not None:
        parts.append(
            f"geolocation against the lattice: median {camera.geolocation_median_m:.1f}"
            f" m, max {camera.geolocation_max_m:.1f} m over "
            f"{camera.geolocation_points} points"
        )
    elif report.get("geolocation_error"):
        parts.append(f"geolocation not checked: {report['geolocation_error']}")
    return "; ".join(parts)
