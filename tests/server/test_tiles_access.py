"""The rasters tiles read, opened once and checked by their descriptor
(``server.core.file_access.opened_inside``, ``server.core.datasets.open_raster``): a file
that leads outside the allowed folders is refused, a link swapped in after the check is
not followed, a raster replaced on disk is read anew, and a FIFO is refused without
blocking. Real GeoTIFFs written here."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine

from server.core.datasets import OPEN_PER_THREAD, open_raster
from server.core.file_access import FileRefused, opened_inside


def write_raster(path: Path, value: int) -> Path:
    """A 16 x 16 uint8 GeoTIFF filled with ``value``."""
    profile = dict(
        driver="GTiff", width=16, height=16, count=1, dtype="uint8", transform=Affine.identity()
    )
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.full((1, 16, 16), value, np.uint8))
    return path


@pytest.fixture
def folders(tmp_path: Path) -> tuple[Path, Path]:
    """(inside: an allowed folder, outside: one that is not)."""
    inside, outside = tmp_path / "inside", tmp_path / "outside"
    inside.mkdir()
    outside.mkdir()
    return inside, outside


def in_thread(function):  # noqa: ANN001, ANN201
    """Run ``function`` in a new thread (a fresh set of kept datasets); its result."""
    result: list = []
    thread = threading.Thread(target=lambda: result.append(_outcome(function)))
    thread.start()
    thread.join()
    if isinstance(result[0], BaseException):
        raise result[0]
    return result[0]


def _outcome(function):  # noqa: ANN001, ANN202
    try:
        return function()
    except BaseException as exc:  # handed back to the calling thread
        return exc


def test_a_raster_linked_from_outside_is_refused(folders: tuple[Path, Path]):
    inside, outside = folders
    secret = write_raster(outside / "secret.tif", 7)
    (inside / "tile.tif").symlink_to(secret)
    with pytest.raises(FileRefused, match="leads outside"):
        in_thread(lambda: open_raster(inside / "tile.tif", (inside,), "browse pyramid"))
    assert in_thread(lambda: int(open_raster(secret).read(1)[0, 0])) == 7  # no roots: read


def test_a_link_swapped_in_after_the_check_is_not_followed(folders: tuple[Path, Path]):
    inside, outside = folders
    path = write_raster(inside / "tile.tif", 1)
    secret = write_raster(outside / "secret.tif", 99)
    descriptor = opened_inside(path, (inside,), "browse pyramid")
    try:
        path.unlink()
        path.symlink_to(secret)  # swapped between the check and the read
        with rasterio.open(f"/proc/self/fd/{descriptor}") as src:
            assert int(src.read(1).max()) == 1
    finally:
        os.close(descriptor)


def test_a_kept_dataset_is_checked_again_against_the_folders_asked(folders: tuple[Path, Path]):
    inside, outside = folders
    path = write_raster(inside / "tile.tif", 3)

    def twice() -> None:
        assert int(open_raster(path, (inside,)).read(1)[0, 0]) == 3
        open_raster(path, (outside,))  # the same version, kept open: still checked

    with pytest.raises(FileRefused, match="leads outside"):
        in_thread(twice)


def test_a_replaced_raster_is_read_anew_and_the_old_one_let_go(folders: tuple[Path, Path]):
    inside, _ = folders
    path = write_raster(inside / "pyramid.tif", 10)

    def read_replace_read() -> tuple[int, int, bool]:
        old = open_raster(path, (inside,))
        first = int(old.read(1)[0, 0])
        os.replace(write_raster(inside / "new.tif", 20), path)  # a rebuild renamed over it
        second = int(open_raster(path, (inside,)).read(1)[0, 0])
        return first, second, old.closed

    assert in_thread(read_replace_read) == (10, 20, True)


def test_at_most_a_few_rasters_stay_open_per_thread(folders: tuple[Path, Path]):
    inside, _ = folders
    paths = [write_raster(inside / f"r{n}.tif", n) for n in range(OPEN_PER_THREAD + 2)]

    def open_all() -> list[bool]:
        datasets = [open_raster(path, (inside,)) for path in paths]
        return [dataset.closed for dataset in datasets]

    assert in_thread(open_all) == [True, True] + [False] * OPEN_PER_THREAD


def test_a_fifo_is_refused_without_waiting_for_a_writer(folders: tuple[Path, Path]):
    inside, _ = folders
    os.mkfifo(inside / "pipe.tif")
    with pytest.raises(FileRefused, match="not a regular file"):
        opened_inside(inside / "pipe.tif", (inside,), "browse pyramid")


def test_missing_files_outside_and_inside_are_told_apart_only_by_the_folders(
    folders: tuple[Path, Path],
):
    """A missing file outside the folders gets the outside answer, as an existing one
    does (no existence oracle); one missing inside is "no such file"."""
    inside, outside = folders
    write_raster(outside / "there.tif", 1)
    answers = []
    for path in (outside / "there.tif", outside / "absent.tif", inside / "absent.tif"):
        with pytest.raises(FileRefused) as refused:
            opened_inside(path, (inside,), "DEM")
        answers.append(str(refused.value).removeprefix(f"DEM {path}"))
    assert answers[0] == answers[1] and "leads outside" in answers[0]
    assert answers[2] == ": no such file"
