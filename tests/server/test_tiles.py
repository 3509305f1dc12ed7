"""Browse pyramids and image tiles: built at ingest (band by band, skipped when current,
lazily for products catalogued before), the tile description's formula, tile pixels
against the image (full resolution exactly; overviews as GDAL's AVERAGE computes them,
and near the true block mean), the stretch, cache headers and the 4xx answers."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import rasterio
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from browse_support import (  # noqa: F401
    _tiny_api,
    _tiny_catalog,
    _tiny_data_dir,
    _tiny_settings,  # (fixtures)
    decode_png,
    products_by_time,
)
from pipeline.formats.image import OhrcImage
from pipeline.formats.label import ProductLabel
from pipeline.formats.pds4 import read_label
from server.api.app import create_app
from server.catalog import browse
from server.catalog.browse import STRETCH_SAMPLE_ROWS, browse_folder, max_zoom, percentile_dn
from server.catalog.ingest import ingest_paths
from server.catalog.tiling import stretch_table
from server.core.db import make_engine, make_sessionmaker, upgrade_to_head
from server.core.models import Product
from server.core.settings import Settings


def image_of(row: Product | ProductLabel) -> np.ndarray:
    """The whole (small) image of a product, DN."""
    label = read_label(row.label_path)
    with OhrcImage.open(label) as image:
        return image.read_window(0, 0, label.samples, label.lines)


def stretched(dn: np.ndarray, low: float, high: float) -> np.ndarray:
    """The linear stretch, written out independently of the server's lookup table."""
    return np.clip(np.floor((dn.astype(float) - low) * 255.0 / (high - low) + 0.5), 0, 255)


def cascaded_average(image: np.ndarray, level: int) -> np.ndarray:
    """GDAL's AVERAGE overviews: each level the 2 x 2 mean of the one before, rounded
    half up, from the image padded by repeating its last row and column."""
    block = 2 ** max_zoom(image.shape[1], image.shape[0])
    rows, cols = -(-image.shape[0] // block) * block, -(-image.shape[1] // block) * block
    values = np.pad(
        image, ((0, rows - image.shape[0]), (0, cols - image.shape[1])), mode="edge"
    ).astype(float)
    for _ in range(level):
        h, w = values.shape[0] // 2, values.shape[1] // 2
        values = np.floor(values.reshape(h, 2, w, 2).mean(axis=(1, 3)) + 0.5)
    return values


def block_mean(image: np.ndarray, factor: int) -> np.ndarray:
    """The exact mean of each whole factor x factor block of the image."""
    h, w = image.shape[0] // factor, image.shape[1] // factor
    return (
        image[: h * factor, : w * factor]
        .astype(float)
        .reshape(h, factor, w, factor)
        .mean(axis=(1, 3))
    )


@pytest.fixture
def big_product(make_product, archive: Path, tiny_api: TestClient) -> ProductLabel:
    """A 700-line, 1100-sample random image (zoom 0..3), catalogued through the API."""
    label = make_product(archive / "big", lines=700, samples=1100)
    assert tiny_api.post("/api/ingest", json={"paths": [str(label)]}).status_code == 200
    return read_label(label)


def tile(api: TestClient, product_id: str, z: int, x: int, y: int, **stretch):
    response = api.get(f"/api/products/{product_id}/tiles/{z}/{x}/{y}.png", params=stretch)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    return decode_png(response.content)


# --- the pyramid -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("width", "height"),
    [(1, 1), (256, 256), (257, 10), (256, 320), (1200, 1600), (12000, 93000), (4096, 4096)],
)
def test_max_zoom_is_the_closed_form(width: int, height: int):
    expected = max(0, math.ceil(math.log2(max(width, height) / 256)))
    assert max_zoom(width, height) == expected
    assert -(-max(width, height) // 2**expected) <= 256


def test_percentile_is_numpy_inverted_cdf():
    values = np.random.default_rng(3).integers(0, 256, 5000) ** 2 // 255
    histogram = np.bincount(values, minlength=256)
    for percent in (0.0, 2.0, 50.0, 98.0, 100.0):
        assert percentile_dn(histogram, percent) == np.percentile(
            values, percent, method="inverted_cdf"
        )


def test_ingest_builds_pyramids_and_skips_current_ones(
    tiny_settings: Settings, tiny_catalog: Session, tiny_archive: Path
):
    folder = browse_folder(tiny_settings.data_dir)
    rows = products_by_time(tiny_catalog)
    for row in rows:
        with rasterio.open(folder / f"{row.id}.tif") as src:
            assert (src.width, src.height, src.count, src.dtypes) == (256, 320, 1, ("uint8",))
            assert src.overviews(1) == [2] and src.block_shapes == [(256, 256)]
            assert src.crs is None
    stamps = {row.id: (folder / f"{row.id}.tif").stat().st_mtime_ns for row in rows}
    again = ingest_paths(
        tiny_catalog, [tiny_archive], tiny_settings.allowed_roots, browse_dir=folder
    )
    assert set(again.counts) == {"unchanged"}
    assert {row.id: (folder / f"{row.id}.tif").stat().st_mtime_ns for row in rows} == stamps


def test_a_changed_image_gets_a_new_pyramid(
    tiny_settings: Settings, tiny_archive: Path, tmp_path: Path, tiny_catalog: Session
):
    folder = browse_folder(tiny_settings.data_dir)
    row = products_by_time(tiny_catalog)[0]
    image_path = Path(row.image_path)
    before = (folder / f"{row.id}.tif").stat().st_mtime_ns
    os.utime(image_path, ns=(image_path.stat().st_atime_ns, row.image_mtime_ns + 10**9))
    try:
        report = ingest_paths(
            tiny_catalog,
            [image_path.with_suffix(".xml")],
            tiny_settings.allowed_roots,
            browse_dir=folder,
        )
        assert report.lines[0].status == "updated"
        assert (folder / f"{row.id}.tif").stat().st_mtime_ns != before
    finally:
        os.utime(image_path, ns=(image_path.stat().st_atime_ns, row.image_mtime_ns))


def test_the_pyramid_is_written_band_by_band(
    big_product, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    whole = tmp_path / "whole.tif"
    stretch = browse.build_pyramid(big_product, whole)  # one band of 1024 rows
    heights = []
    read = OhrcImage.read_window
    monkeypatch.setattr(
        OhrcImage,
        "read_window",
        lambda self, x, y, w, h: heights.append(h) or read(self, x, y, w, h),
    )
    monkeypatch.setattr(browse, "BAND_ROWS", 256)
    banded = tmp_path / "banded.tif"
    assert browse.build_pyramid(big_product, banded) == stretch
    assert max(heights) == 256 and len(heights) >= 3
    for level in (None, 0, 1, 2):
        with (
            rasterio.open(whole, overview_level=level) as a,
            rasterio.open(banded, overview_level=level) as b,
        ):
            assert np.array_equal(a.read(1), b.read(1))


def test_products_catalogued_before_get_their_pyramid_at_the_first_request(
    tiny_settings: Settings, tiny_archive: Path
):
    upgrade_to_head(tiny_settings.database_url)
    engine = make_engine(tiny_settings.database_url)
    with make_sessionmaker(engine)() as session:
        ingest_paths(session, [tiny_archive], tiny_settings.allowed_roots)  # no browse dir
        product_id = products_by_time(session)[0].id
    engine.dispose()
    with TestClient(create_app(tiny_settings)) as api:
        assert not browse_folder(tiny_settings.data_dir).exists()
        assert api.get(f"/api/products/{product_id}/tiles").status_code == 200
        assert (browse_folder(tiny_settings.data_dir) / f"{product_id}.tif").is_file()


# --- description and pixels -------------------------------------------------------------------


def test_tile_description_follows_the_formula(tiny_api: TestClient, tiny_catalog: Session):
    row = products_by_time(tiny_catalog)[0]
    info = tiny_api.get(f"/api/products/{row.id}/tiles").json()
    zoom = math.ceil(math.log2(320 / 256))
    step = math.ceil(320 / STRETCH_SAMPLE_ROWS)
    low, high = np.percentile(image_of(row)[::step], [2, 98], method="inverted_cdf")
    assert info == {
        "width": 256,
        "height": 320,
        "tile_size": 256,
        "max_zoom": zoom,
        "resolutions": [2 ** (zoom - z) for z in range(zoom + 1)],
        "url": f"/api/products/{row.id}/tiles/{{z}}/{{x}}/{{y}}.png",
        "stretch": {"low": low, "high": high},
    }


def test_full_resolution_tiles_are_the_stretched_image(tiny_api: TestClient, tiny_catalog: Session):
    row = products_by_time(tiny_catalog)[1]
    info = tiny_api.get(f"/api/products/{row.id}/tiles").json()
    low, high = info["stretch"]["low"], info["stretch"]["high"]
    image = image_of(row)
    top = tile(tiny_api, row.id, 1, 0, 0)
    assert top.shape == (256, 256) and top.dtype == np.uint8  # 8-bit greyscale
    assert np.array_equal(top, stretched(image[:256], low, high))
    bottom = tile(tiny_api, row.id, 1, 0, 1)  # rows 256..319, then transparent
    assert bottom.shape == (256, 256, 4)
    assert np.array_equal(bottom[:64, :, 0], stretched(image[256:], low, high))
    assert (bottom[:64, :, 3] == 255).all() and (bottom[64:, :, 3] == 0).all()
    custom = tile(tiny_api, row.id, 1, 0, 0, low=40, high=90.5)
    assert np.array_equal(custom, stretched(image[:256], 40, 90.5))


def test_stretch_table_maps_low_to_black_and_high_to_white():
    table = stretch_table(10.0, 200.0)
    assert (table[:11] == 0).all() and (table[200:] == 255).all()
    assert table[105] == round(95 * 255 / 190)
    assert np.array_equal(stretch_table(0.0, 255.0), np.arange(256))


def test_overview_tiles_are_gdal_averages_near_the_block_mean(tiny_api: TestClient, big_product):
    image = image_of(big_product)
    for z, level in ((2, 1), (1, 2), (0, 3)):
        factor = 2**level
        pixels = tile(tiny_api, big_product.product_id, z, 0, 0, low=0, high=255)
        valid = (-(-700 // factor), -(-1100 // factor))
        if z == 0:
            assert (pixels[..., 3] == 255).sum() == valid[0] * valid[1]
        grey = pixels[..., 0] if pixels.ndim == 3 else pixels
        rows, cols = min(256, valid[0]), min(256, valid[1])
        expected = cascaded_average(image, level)[:rows, :cols]
        assert np.array_equal(grey[:rows, :cols], expected), f"zoom {z}"
        mean = block_mean(image, factor)
        inner = grey[: min(rows, mean.shape[0]), : min(cols, mean.shape[1])]
        assert np.abs(inner - mean[: inner.shape[0], : inner.shape[1]]).max() <= 0.5 * level


def test_a_tile_addresses_its_image_columns_and_rows(tiny_api: TestClient, big_product):
    image = image_of(big_product)
    pixels = tile(tiny_api, big_product.product_id, 3, 4, 2, low=0, high=255)  # r = 1
    assert pixels.shape == (256, 256, 4)  # columns 1024..1099, rows 512..699
    assert np.array_equal(pixels[:188, :76, 0], image[512:700, 1024:1100])
    assert (pixels[188:, :, 3] == 0).all() and (pixels[:, 76:, 3] == 0).all()
    coarse = tile(tiny_api, big_product.product_id, 2, 1, 1, low=0, high=255)  # r = 2
    assert np.array_equal(coarse[:94, :, 0], cascaded_average(image, 1)[256:350, 256:512])
    assert (coarse[94:, :, 3] == 0).all()


# --- cache headers and errors ----------------------------------------------------------------


def test_tiles_carry_an_etag_and_answer_304(tiny_api: TestClient, tiny_catalog: Session):
    row = products_by_time(tiny_catalog)[0]
    url = f"/api/products/{row.id}/tiles/0/0/0.png"
    first = tiny_api.get(url)
    etag = first.headers["etag"]
    assert "max-age" in first.headers["cache-control"]
    again = tiny_api.get(url, headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""
    other = tiny_api.get(url, params={"low": 10, "high": 100})
    assert other.status_code == 200 and other.headers["etag"] != etag


def test_a_tile_rendered_once_is_kept_for_the_next_viewer(
    tiny_api: TestClient, tiny_catalog: Session, monkeypatch: pytest.MonkeyPatch
):
    import server.api.routers.tiles as tile_routes
    from server.api.http_cache import KEPT

    KEPT.clear()
    renders = []
    render = tile_routes.tile_png
    monkeypatch.setattr(tile_routes, "tile_png", lambda *a: renders.append(a) or render(*a))
    row = products_by_time(tiny_catalog)[0]
    url = f"/api/products/{row.id}/tiles/0/0/0.png"
    first, second = tiny_api.get(url), tiny_api.get(url)
    assert first.content == second.content and len(renders) == 1
    for low in (1.0000001, 1.0000002):  # stretches that differ anywhere are rendered apart
        assert tiny_api.get(url, params={"low": low, "high": 200}).status_code == 200
    assert len(renders) == 3


@pytest.mark.parametrize(
    ("path", "status", "words"),
    [
        ("/api/products/nope/tiles", 404, "no product 'nope'"),
        ("/api/products/nope/tiles/0/0/0.png", 404, "no product 'nope'"),
        ("/api/products/{id}/tiles/2/0/0.png", 404, "zoom 2 is outside 0..1"),
        ("/api/products/{id}/tiles/-1/0/0.png", 404, "zoom -1 is outside 0..1"),
        ("/api/products/{id}/tiles/1/1/0.png", 404, "x 0..0 and y 0..1"),
        ("/api/products/{id}/tiles/0/0/1.png", 404, "x 0..0 and y 0..0"),
        ("/api/products/{id}/tiles/1/0/-1.png", 404, "outside zoom 1"),
        ("/api/products/{id}/tiles/1/0/0.png?low=90&high=20", 422, "low (90) must be less than"),
        ("/api/products/{id}/tiles/1/0/0.png?high=300", 422, "high"),
    ],
)
def test_bad_tile_requests(
    tiny_api: TestClient, tiny_catalog: Session, path: str, status: int, words: str
):
    product_id = products_by_time(tiny_catalog)[0].id
    response = tiny_api.get(path.replace("{id}", product_id))
    assert response.status_code == status, response.text
    assert words in str(response.json()["detail"])


def test_a_product_without_its_image_has_no_tiles(
    tiny_api: TestClient, make_product, archive: Path
):
    label = make_product(archive / "labels", lines=64, samples=64, with_image=False)
    assert tiny_api.post("/api/ingest", json={"paths": [str(label)]}).status_code == 200
    product_id = label.stem
    for path in ("tiles", "tiles/0/0/0.png"):
        response = tiny_api.get(f"/api/products/{product_id}/{path}")
        assert response.status_code == 409
        assert "has no image (image missing)" in response.json()["detail"]
