"""Checks shared by job submission and the geometry endpoints: a crop window inside its
product's image, a product ready for processing (image and valid camera present).

Each check raises ``pipeline.errors.OhrcError`` (or returns a reason) with a message naming
what to fix; callers turn it into their own answer (a 422 naming the request field, a 409).
"""

from __future__ import annotations

from collections.abc import Sequence

from pipeline.formats.product import Window
from server.core.models import Product


def checked_window(values: Sequence[int], product: Product, name: str) -> Window:
    """The window <x, y, width, height> (full-image pixels), checked to have pixels and to
    lie inside the product's image; OhrcError naming ``name`` and the image size otherwise."""
    window = Window.of(values, name)
    window.check_inside(product.lines, product.samples, name)
    return window


NO_CAMERA_FILE = "no camera file beside the label"
"""Why a product without an ISD beside its label and no camera built has none."""


def camera_advice(label_path: str) -> str:
    """How to give the product of ``label_path`` a camera (docs/cameras.md)."""
    return (
        "to give it one, ingest it with SPICE kernels (`ohrc ingest PATH --kernels DIR`, "
        "or OHRC_KERNELS for the server), or put its .oat orbit and attitude file beside "
        "the label or in the download's miscellaneous/ folder and ingest again, or write "
        f"its ISD with `ohrc camera {label_path} --kernels DIR` and ingest again"
    )


def processing_problem(product: Product) -> str | None:
    """Why the product cannot be processed (its image or a valid camera is missing, with
    how to give it one), or None when it can."""
    if product.image_status != "ok":
        return (
            f"product {product.id}: {product.image_status} (expected beside {product.label_path})"
        )
    camera = product.camera
    if camera is None or camera.status != "ok":
        reason = camera.status if camera else NO_CAMERA_FILE
        return (
            f"product {product.id} has no usable camera: {reason}; "
            f"{camera_advice(product.label_path)}"
        )
    return None
