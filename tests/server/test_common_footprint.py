"""The pair page's common footprint against the truth: on the tiny synthetic archive, whose
supplied cameras are off by hundreds of metres (``pipeline.synthetic.archive.ErrorSpec``),
the outline the API draws on the left image matches the part of it that really sees the
right image's ground, computed with the truth cameras the archive keeps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient
from shapely.geometry import Polygon, box
from sqlalchemy.orm import Session

from browse_support import (  # noqa: F401
    _tiny_api,
    _tiny_catalog,
    _tiny_data_dir,
    _tiny_settings,
    first_pair,
)
from jobs_support import tiny_archive  # noqa: F401
from pipeline.camera.isd import load_isd
from pipeline.camera.linescan import LinescanCamera
from pipeline.formats.product import Product
from pipeline.stages.crop import image_border
from server.core.models import Product as ProductRow


def _truth_camera(archive: Path, product: Product) -> LinescanCamera:
    """The truth camera of a synthetic product (truth/<site>/<id>_truth_isd.json)."""
    (path,) = (archive.parent / "truth").glob(f"*/{product.label.product_id}_truth_isd.json")
    return LinescanCamera(load_isd(path))


def test_the_common_footprint_is_where_the_images_really_overlap(
    tiny_api: TestClient, tiny_catalog: Session, tiny_archive: Path
):
    pair = first_pair(tiny_catalog)
    left, right = (
        Product.open(tiny_catalog.get(ProductRow, i).label_path)
        for i in (pair.left_id, pair.right_id)
    )
    ring = tiny_api.get(f"/api/pairs/{pair.id}/overlap").json()["left"]
    drawn = Polygon(ring)
    # The truth: the right image's border through the truth cameras into the left image
    # (on the sphere: the site's relief, tens of metres, moves it by a pixel or two).
    ground = _truth_camera(tiny_archive, right).image_to_ground(
        *image_border(right.label.lines, right.label.samples), 0.0
    )
    line, sample = _truth_camera(tiny_archive, left).ground_to_image(ground)
    image = box(0, 0, left.label.samples, left.label.lines)
    truth = Polygon(zip(sample, line)).buffer(0).intersection(image)
    assert truth.area > 0.5 * image.area  # the pair overlaps widely
    overlap = drawn.intersection(truth).area / drawn.union(truth).area
    assert overlap > 0.9, f"drawn and true common footprints share {overlap:.0%}"
    assert abs(drawn.area - truth.area) < 0.1 * image.area
    assert np.isfinite(np.array(ring)).all()


def test_the_whole_overlap_window_covers_the_common_footprint(
    tiny_api: TestClient, tiny_catalog: Session
):
    pair = first_pair(tiny_catalog)
    left = Product.open(tiny_catalog.get(ProductRow, pair.left_id).label_path)
    overlap = tiny_api.get(f"/api/pairs/{pair.id}/overlap").json()
    x, y, width, height = overlap["whole_window"]
    ring = Polygon(overlap["left"])
    x0, y0, x1, y1 = ring.bounds
    # The whole pixels around the drawn footprint, inside the image: no more, no less.
    assert (x, y) == (max(0, int(np.floor(x0))), max(0, int(np.floor(y0))))
    assert x + width == min(left.label.samples, int(np.ceil(x1)))
    assert y + height == min(left.label.lines, int(np.ceil(y1)))
    assert box(x, y, x + width, y + height).contains(ring.buffer(-1e-6))
