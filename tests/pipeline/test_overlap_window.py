"""The whole-overlap window (pipeline.stages.crop.whole_overlap_window): an image with
itself is the whole image; a known shift of the cameras moves the window by as much; for a
real pair, the window found through the supplied (misplaced) cameras and a coarse match is
the one the true cameras give."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.formats.product import Product
from pipeline.stages.crop import seen_part, whole_overlap_window
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import tiny


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny-overlap")
    build_archive(tiny(), out)
    return out


def products(archive: Path, truth: bool = False) -> list[Product]:
    labels = sorted((archive / "archive" / "tiny").glob("*.xml"))
    if not truth:
        return [Product.open(p) for p in labels]
    return [
        Product.open(p, archive / "truth" / "tiny" / f"{p.stem}_truth_isd.json") for p in labels
    ]


def test_an_image_with_itself_overlaps_whole(archive):
    image = products(archive)[0]
    window = whole_overlap_window(image, image)
    assert window.as_list() == [0, 0, image.label.samples, image.label.lines]


def test_a_camera_shift_moves_the_window_by_as_much(archive):
    # the second image's pixel (x, y) sees what its camera projects at (x - 30, y - 20):
    # only the first image's pixels up to 256 - 30, 320 - 20 are seen by it
    image = products(archive)[0]
    assert seen_part(image, image, 0.0, (30, 20)).as_list() == [0, 0, 226, 300]
    assert seen_part(image, image, 0.0, (-30, 0)).as_list() == [30, 0, 226, 320]


def test_the_window_through_misplaced_cameras_is_the_true_one(archive):
    supplied, truth = products(archive), products(archive, truth=True)
    found = whole_overlap_window(supplied[0], supplied[1])
    true = seen_part(truth[1], truth[0], 0.0, (0, 0))
    from_cameras = seen_part(supplied[1], supplied[0], 0.0, (0, 0))
    assert max(abs(a - b) for a, b in zip(found.as_list(), true.as_list())) <= 3
    # the supplied cameras alone miss it by more
    assert max(abs(a - b) for a, b in zip(from_cameras.as_list(), true.as_list())) > 10
