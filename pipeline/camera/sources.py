"""Where a product's camera comes from when no ISD sits beside its label (docs/cameras.md):
SPICE kernels first, then the product's own orbit and attitude file (``.oat``).

An archive download lays a product out as ``data/<level>/<YYYYMMDD>/<id>.xml`` with its
orbit and attitude file in ``miscellaneous/<level>/<YYYYMMDD>/``; the file's name carries
the product's acquisition time (``<YYYYMMDD>T<HHMMSSssss>``) as the label's does.
"""
from __future__ import annotations

import re
from pathlib import Path

from pipeline.camera.isd_build import Camera, isd_from_kernels
from pipeline.camera.spice_kernels import KernelSet
from pipeline.errors import CameraError
from pipeline.label import ProductLabel

_TIME_TOKEN = re.compile(r"\d{8}T\d{6,10}", re.I)


def time_token(name: str) -> str | None:
    """The ``YYYYMMDDTHHMMSSssss`` acquisition time in an OHRC file name, lower case."""
    found = _TIME_TOKEN.search(name)
    return found.group(0).lower() if found else None


def oat_folders(label: ProductLabel) -> list[Path]:
    """Folders that may hold the label's ``.oat`` file: the label's own, and the download's
    ``miscellaneous/<level>/<day>/`` beside ``data/<level>/<day>/``."""
    folder = label.label_path.parent
    folders = [folder]
    parts = folder.parts
    if len(parts) >= 3 and parts[-3].lower() == "data":
        folders.append(Path(*parts[:-3], "miscellaneous", parts[-2], parts[-1]))
    return folders


def find_oat(label: ProductLabel) -> Path | None:
    """The product's orbit and attitude file: ``<stem>.oat`` beside the label, or the
    ``.oat`` of the same acquisition time in the download's miscellaneous folder."""
    token = time_token(label.product_id)
    for folder in oat_folders(label):
        if not folder.is_dir():
            continue
        named = folder / f"{label.label_path.stem}.oat"
        if named.is_file():
            return named
        matches = sorted(p for p in folder.glob("*.oat")
                         if token and time_token(p.name) == token)
        if matches:
            return matches[0]
    return None


def build_camera(label: ProductLabel, kernels: KernelSet | None = None,
                 oat: Path | None = None, line_time: str = "label") -> Camera:
    """The product's camera: from ``kernels`` when they cover it, otherwise from its
    ``.oat`` file (``oat``, or found by ``find_oat``). CameraError says what was tried and
    how to give the product a camera."""
    tried: list[str] = []
    if kernels is not None:
        try:
            return isd_from_kernels(label, kernels, line_time)
        except CameraError as exc:
            tried.append(str(exc))
    oat = oat or find_oat(label)
    if oat is not None:
        from pipeline.camera.oat import isd_from_oat  # numpy parsing, imported when used

        try:
            isd, report = isd_from_oat(label, oat, line_time)
            return Camera(isd, "oat", report)
        except CameraError as exc:
            tried.append(str(exc))
    else:
        looked = ", ".join(str(f) for f in oat_folders(label))
        tried.append(f"no .oat file found (looked in {looked})")
    raise CameraError(f"{label.product_id}: no camera: {'; '.join(tried)}. Give a SPICE "
                      "kernels folder (--kernels DIR or OHRC_KERNELS) or the product's "
                      ".oat orbit and attitude file (--oat FILE)")
