"""numba's cache folder follows the package's sources: a kernel compiled by one version is
never run by another (``pipeline.numba_cache_dir``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from pipeline import numba_cache_dir


def _cache_dir_of_a_new_process(environment: dict[str, str], first: str = "") -> str:
    """numba's cache folder in a new interpreter that imports ``first``, then pipeline."""
    code = f"{first}import pipeline, numba; print(numba.config.CACHE_DIR)"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"} | environment
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1]


def test_the_folder_is_named_by_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    package = tmp_path / "package"
    (package / "inner").mkdir(parents=True)
    (package / "inner" / "kernel.py").write_text("STEP = 1\n")
    first = numba_cache_dir(package)
    assert first == numba_cache_dir(package) and first.is_dir()
    assert first.parent == tmp_path / "cache" / "ohrc-dem-studio" / "numba"
    (package / "inner" / "kernel.py").write_text("STEP = 2\n")  # a dependency changes alone
    assert numba_cache_dir(package) != first


def test_importing_the_pipeline_sets_numba_s_folder_unless_the_environment_does(tmp_path):
    cache = tmp_path / "cache"
    expected = str(Path("ohrc-dem-studio", "numba", numba_cache_dir().name))
    for first in ("", "import numba; "):  # numba already imported: its setting is changed too
        folder = _cache_dir_of_a_new_process({"XDG_CACHE_HOME": str(cache)}, first)
        assert folder == str(cache / expected)
    own = str(tmp_path / "own")
    assert _cache_dir_of_a_new_process({"NUMBA_CACHE_DIR": own}) == own


def test_an_unwritable_cache_home_falls_back_to_the_temporary_folder(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.write_text("a file, not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    folder = numba_cache_dir()
    assert Path(tempfile.gettempdir()) in folder.parents and folder.is_dir()
