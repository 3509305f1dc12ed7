"""Where a product's camera comes from when no ISD sits beside its label (docs/cameras.md):
SPICE kernels first, then the product's own orbit and attitude file (``.oat``, found in the
download's layout by ``pipeline.formats.download.find_oat``)."""

from __future__ import annotations

from pathlib import Path

from pipeline.camera.isd_build import Camera, isd_from_kernels
from pipeline.camera.spice_kernels import KernelSet
from pipeline.errors import CameraError
from pipeline.formats.download import download_folders, find_oat
from pipeline.formats.label import ProductLabel


def build_camera(
    label: ProductLabel,
    kernels: KernelSet | None = None,
    oat: Path | None = None,
    line_time: str = "label",
) -> Camera:
    """The product's camera: from ``kernels`` when they cover it, otherwise from its
    ``.oat`` file (``oat``, or found by ``find_oat``). CameraError says what was tried (the
    caller adds how its user gives the product a camera)."""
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
        looked = ", ".join(str(f) for f in download_folders(label, "miscellaneous"))
        tried.append(f"no .oat file found (looked in {looked})")
    raise CameraError(f"{label.product_id}: no camera: {'; '.join(tried)}")
