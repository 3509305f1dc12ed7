"""Checks shared by job submission and the geometry endpoints: a crop window inside its
product's image, a product ready for processing (image and valid camera present).

Each check raises ``pipeline.errors.OhrcError`` (or returns a reason) with a message naming
what to fix; callers turn it into their own answer (a 422 naming the request field, a 409).
"""
from __future__ import annotations

from collections.abc import Sequence

from pipeline.product import Window
from server.models import Product


def checked_window(values: Sequence[int], product: Product, name: str) -> Window:
    """The window <x, y, width, height> (full-image pixels), checked to have pixels and to
    lie inside the product's image; OhrcError naming ``name`` and the image size otherwise."""
    window = Window.of(values, name)
    window.check_inside(product.lines, product.samples, name)
    return window


def processing_problem(product: Product) -> str | None:
    """Why the product cannot be processed (its image or a valid camera is missing), or
    None when it can."""
    if product.image_status != "ok":
        return f"product {product.id}: {product.image_status} (expected beside " \
               f"{product.label_path})"
    camera = product.camera
    if camera is None or camera.status != "ok":
        reason = camera.status if camera else "no camera file beside the label"
        return f"product {product.id} has no usable camera: {reason}"
    return None

