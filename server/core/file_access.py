"""One rule for every file the server or a job opens: its real path (every symbolic link
resolved) lies inside one of the folders the server may read.

Those folders are the archive roots and the data directory (``Settings.allowed_roots``),
and for SPICE kernels the ``OHRC_KERNELS`` folder too. The rule covers a product's label,
its image, its ISD (beside the label, or built at ingest), its download's ancillary files
(``.oat``, ``.oath``, the longitude/latitude lattice, the browse image), reference DTMs,
the DEMs of a mosaic and the kernels. It is checked twice:

- at ingest, before a file is read or hashed: a product one of whose files leads outside
  is not catalogued (nor changed, when it was), and its report says which file and why;
- at open, because a file can be replaced by a link after ingest: the geometry endpoints
  (propose-window, overlap), job submission (stereo and mosaic), DTM tiles, legends and
  profiles, the 3D view, and the worker just before it starts a job's process.

An ISD is also refused when its JSON nests deeper than ``MAX_JSON_DEPTH`` (a camera error
for that file: Python's parser would exhaust its stack on it).

The rasters the API reads (``server.core.datasets``) are opened once and checked by their
descriptor (``opened_inside``): a link swapped in between the check and the read is not
followed there. Elsewhere a link swapped in between the check and the open (milliseconds
for the API; for a job, the time until a stage opens the file) is followed.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import CameraError, OhrcError
from server.core.paths import PathRefused, check_path_text, is_inside

MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays and objects accepted in an ISD (real ones nest 4 deep)."""
MAX_ISD_BYTES = 256 * 1024 * 1024
"""Largest ISD read (real ones are a few MB)."""
_JSON_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_OUTSIDE = "leads outside the archive roots and the data directory (symbolic link?): not read"


class FileRefused(PathRefused):
    """A file the server would open leads outside the allowed folders, or is missing;
    ``kind`` says what it is (label, image, camera, dtm, oat...), ``path`` the file as named,
    ``field`` the request or spec field it belongs to (when there is one)."""

    def __init__(self, message: str, path: str | Path, kind: str, field: str | None = None) -> None:
        super().__init__(message)
        self.path, self.kind, self.field = str(path), kind, field


def real_file(
    path: str | Path, roots: Sequence[Path], kind: str = "file", field: str | None = None
) -> Path:
    """The real path of the existing file ``path`` names, which must lie inside one of
    the (resolved) ``roots``; FileRefused otherwise."""
    text = str(path)
    try:
        check_path_text(text, kind)
        real = Path(os.path.realpath(text))
    except (PathRefused, OSError, ValueError) as exc:
        raise FileRefused(f"{kind} {text}: {exc}", text, kind, field) from None
    if not _inside(real, roots):
        raise FileRefused(f"{kind} {text} {_OUTSIDE}", text, kind, field)
    if not real.is_file():
        raise FileRefused(f"{kind} {text}: no such file", text, kind, field)
    return real


def opened_inside(
    path: str | Path, roots: Sequence[Path] | None, kind: str = "file", field: str | None = None
) -> int:
    """A read-only descriptor of the regular file ``path`` names, once the real path of
    the file actually opened (the descriptor's, read from ``/proc/self/fd``: Linux) lies
    inside one of ``roots`` (None: anywhere); FileRefused otherwise. Whatever replaces the
    path afterwards, reads through the descriptor read the checked file. The caller closes
    it."""
    text = str(path)
    try:
        check_path_text(text, kind)
        descriptor = os.open(text, os.O_RDONLY | os.O_CLOEXEC | os.O_NONBLOCK)
    except (PathRefused, OSError, ValueError) as exc:
        if roots is not None and not _inside(Path(os.path.realpath(text)), roots):
            raise FileRefused(f"{kind} {text} {_OUTSIDE}", text, kind, field) from None
        raise FileRefused(f"{kind} {text}: {_reason(exc)}", text, kind, field) from None
    try:
        check_descriptor(descriptor, text, roots, kind, field)
    except BaseException:
        os.close(descriptor)
        raise
    return descriptor


def check_descriptor(
    descriptor: int,
    path: str | Path,
    roots: Sequence[Path] | None,
    kind: str = "file",
    field: str | None = None,
) -> None:
    """FileRefused unless the open ``descriptor`` (of the file ``path`` named) is a
    regular file whose real path lies inside one of ``roots`` (None: anywhere)."""
    real = Path(os.readlink(f"/proc/self/fd/{descriptor}"))
    if roots is not None and not _inside(real, roots):
        raise FileRefused(f"{kind} {path} {_OUTSIDE}", path, kind, field)
    if not stat.S_ISREG(os.fstat(descriptor).st_mode):
        raise FileRefused(f"{kind} {path}: not a regular file", path, kind, field)


def _inside(real: Path, roots: Sequence[Path]) -> bool:
    return is_inside(real, [Path(root).resolve() for root in roots])


def _reason(exc: Exception) -> str:
    return "no such file" if isinstance(exc, FileNotFoundError) else str(exc)


def check_inside(
    path: str | Path, roots: Sequence[Path], kind: str = "file", field: str | None = None
) -> None:
    """Refuse ``path`` when it exists and its real path lies outside ``roots`` (a missing
    file is the caller's to report)."""
    if os.path.lexists(path):
        real_file(path, roots, kind, field)


# --- products ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CheckedProduct:
    """A product's files, each checked: the label, its image (None when absent), its ISD
    (None when it has none) and the ancillary files of its download by kind."""

    label: Path
    image: Path | None
    isd: Path | None
    ancillary: Mapping[str, str]


def check_product(
    label: Any, roots: Sequence[Path], camera: str | Path | None = None, field: str | None = None
) -> CheckedProduct:
    """Check every file of a product whose label (``pipeline.label.ProductLabel``) has
    been read: the label itself, the image it names, the ISD ``camera`` (a camera built at
    ingest) or else the one beside the label, and the download's ancillary files.
    FileRefused naming the first file that leads outside; an ISD nested too deep is a
    CameraError."""
    from pipeline.camera import find_isd
    from pipeline.formats.download import find_ancillary

    checked_label = real_file(label.label_path, roots, "label", field)
    image = label.image_path
    if image is not None:
        check_inside(image, roots, "image", field)
    isd = Path(camera) if camera else find_isd(label)
    if isd is not None:
        isd = real_file(isd, roots, "camera", field)
    ancillary = find_ancillary(label)
    for kind, path in ancillary.items():
        real_file(path, roots, kind, field)
    return CheckedProduct(
        checked_label, image if image and image.is_file() else None, isd, ancillary
    )


def open_checked_label(
    label_path: str | Path, roots: Sequence[Path], field: str | None = None
) -> Any:
    """The label at ``label_path`` once its real path is known to lie inside ``roots``
    (read from the real path)."""
    from pipeline.formats.pds4 import read_label

    return read_label(real_file(label_path, roots, "label", field))


def check_product_files(
    label_path: str | Path,
    roots: Sequence[Path],
    camera: str | Path | None = None,
    field: str | None = None,
) -> CheckedProduct:
    """``check_product`` for a product named by its label path (the label is read from
    its real path, once that is checked), with the ISD's nesting checked too."""
    checked = check_product(open_checked_label(label_path, roots, field), roots, camera, field)
    if checked.isd is not None:
        check_json_depth(checked.isd)
    return checked


# --- job specs --------------------------------------------------------------------------


def check_job_files(spec: Mapping[str, Any], roots: Sequence[Path]) -> None:
    """Check every input file a job spec names before the job opens it: each side's
    label, image and ISD (``<side>_camera``, else the one beside the label), the reference
    DTM and a mosaic's DEMs. FileRefused, ``field`` naming the spec entry (an ISD nested
    too deep too); an unreadable label is the job's to report."""
    for side in ("left", "right"):
        if isinstance(spec.get(side), (str, Path)):
            try:
                check_product_files(spec[side], roots, spec.get(f"{side}_camera"), side)
            except CameraError as exc:  # an ISD nested too deep
                raise FileRefused(str(exc), spec[side], "camera", side) from None
            except OhrcError:  # a label that cannot be read: the job says why
                continue
    if spec.get("reference_dtm"):
        real_file(spec["reference_dtm"], roots, "reference DTM", "reference_dtm")
    for index, dem in enumerate(spec.get("dems") or ()):
        real_file(dem, roots, "DEM", f"dems.{index}")


# --- kernels ----------------------------------------------------------------------------


def check_kernel_folder(kernels: str | Path, roots: Sequence[Path]) -> tuple[Path, ...]:
    """The folders kernel files may come from (``kernels`` itself, or a meta-kernel's
    folder, and ``roots``), once every kernel file in the folder is found inside them
    (FileRefused naming the first that leads outside)."""
    from pipeline.camera.spice_kernels import _kind

    place = Path(kernels).resolve()
    allowed = (place.parent if place.is_file() else place, *roots)
    if place.is_dir():
        for folder, dirs, names in os.walk(place):
            dirs[:] = [d for d in dirs if not d.startswith(".")]
            for name in names:
                if not name.startswith(".") and _kind(Path(name)):
                    real_file(Path(folder) / name, allowed, "kernel")
    return allowed


def check_kernel_files(paths: Iterable[Path], allowed: Sequence[Path]) -> None:
    """Refuse kernels (as a meta-kernel lists them) whose real path lies outside ``allowed``."""
    for path in paths:
        real_file(path, allowed, "kernel")


# --- JSON nesting -----------------------------------------------------------------------


def json_depth(data: bytes) -> int:
    """The deepest nesting of arrays and objects in JSON text (strings skipped), without
    parsing it."""
    bare = np.frombuffer(_JSON_STRING.sub(b'""', data), dtype=np.uint8)
    if bare.size == 0:
        return 0
    steps = np.isin(bare, (ord("["), ord("{"))).astype(np.int64) - np.isin(
        bare, (ord("]"), ord("}"))
    )
    return int(np.cumsum(steps).max(initial=0))


def check_json_depth(path: Path, limit: int = MAX_JSON_DEPTH) -> None:
    """CameraError when the ISD at ``path`` is too large or nests deeper than ``limit``."""
    try:
        size = path.stat().st_size
        if size > MAX_ISD_BYTES:
            raise CameraError(
                f"{path}: {size:,} bytes, larger than an ISD can be ({MAX_ISD_BYTES:,})"
            )
        depth = json_depth(path.read_bytes())
    except OSError as exc:
        raise CameraError(f"{path}: cannot read the camera file ({exc.strerror or exc})") from None
    if depth > limit:
        raise CameraError(f"{path}: JSON nested {depth} levels deep (at most {limit}): not an ISD")
