"""Atomic writing of arrays: a complete file or the previous one, never a partial file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.fileio import mapped_array, save_arrays


def test_arrays_round_trip_as_npz_and_npy(tmp_path: Path) -> None:
    xyz = np.arange(12.0).reshape(4, 3)
    error = np.linspace(0, 1, 4, dtype=np.float32)
    save_arrays(tmp_path / "points.npz", xyz=xyz, error=error)
    with np.load(tmp_path / "points.npz") as data:
        assert np.array_equal(data["xyz"], xyz) and data["error"].dtype == np.float32
    save_arrays(tmp_path / "part.npy", array=xyz)
    assert np.array_equal(np.load(tmp_path / "part.npy"), xyz)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.npy", "points.npz"]


def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "points.npz"
    save_arrays(target, xyz=np.ones((2, 3)))
    before = target.read_bytes()

    class Unsaveable:
        def __array__(self, *args, **kwargs):
            raise RuntimeError("the array cannot be read")

    with pytest.raises(RuntimeError, match="cannot be read"):
        save_arrays(target, xyz=np.zeros((5, 3)), error=Unsaveable())
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["points.npz"]


def test_an_array_of_a_saved_npz_is_mapped_as_it_was_saved(tmp_path: Path) -> None:
    """``mapped_array`` gives each array of a ``save_arrays`` file as a read-only map with
    its values, dtype and order; a compressed file's array is read whole, the same."""
    rng = np.random.default_rng(7)
    xyz, error = rng.normal(size=(10001, 3)), rng.random(10001).astype(np.float32)
    save_arrays(tmp_path / "points.npz", xyz=xyz, error=error, later=np.asfortranarray(xyz))
    mapped = mapped_array(tmp_path / "points.npz", "xyz")
    assert isinstance(mapped, np.memmap) and not mapped.flags.writeable
    np.testing.assert_array_equal(mapped[::7], xyz[::7])
    assert mapped_array(tmp_path / "points.npz", "error").dtype == np.float32
    np.testing.assert_array_equal(mapped_array(tmp_path / "points.npz", "error"), error)
    np.testing.assert_array_equal(mapped_array(tmp_path / "points.npz", "later"), xyz)
    np.savez_compressed(tmp_path / "packed.npz", xyz=xyz)
    np.testing.assert_array_equal(mapped_array(tmp_path / "packed.npz", "xyz"), xyz)
    save_arrays(tmp_path / "none.npz", xyz=np.empty((0, 3)))
    assert mapped_array(tmp_path / "none.npz", "xyz").shape == (0, 3)
