"""A Chandrayaan-2 archive download (a PRADAN zip, or the folder it unpacks to) and the
ancillary files of each product in it.

A download lays a product out as ``data/<level>/<YYYYMMDD>/<id>.xml`` and ``.img``, with
beside ``data/`` (same level and day):

- ``geometry/``: the longitude/latitude lattice ``<...>_g_grd_<...>.csv`` (and its label),
  read by ``pipeline.camera.geolocation``;
- ``miscellaneous/``: the orbit and attitude file ``.oat`` and its header ``.oath``
  (``pipeline.camera.oat``);
- ``browse/``: the browse image ``<...>_b_brw_<...>.png`` (and its label).

An ancillary file belongs to the product whose acquisition time its name carries
(``time_token``); it is looked for beside the label first, then in
the download's folder of its kind. The labels of the geometry and browse products are not
image labels: ``is_ancillary_label`` tells them apart.
"""

from __future__ import annotations

import re
from pathlib import Path

from pipeline.formats.label import ProductLabel

_TIME_TOKEN = re.compile(r"\d{8}T\d{6,10}", re.I)

DATA_AREA = "data"
ANCILLARY_AREAS = ("geometry", "miscellaneous", "browse")
"""The download's folders beside ``data/``, each ``<area>/<level>/<YYYYMMDD>/``."""
ANCILLARY_KINDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "oat": ("miscellaneous", ("*.oat",)),
    "oath": ("miscellaneous", ("*.oath",)),
    "grid": ("geometry", ("*_g_grd_*.csv",)),
    "browse": ("browse", ("*_b_brw_*.png", "*_b_brw_*.jpg")),
}
"""Each kind of ancillary file: the download folder it lives in and its name patterns."""
ANCILLARY_NAME_TOKENS = ("_g_grd_", "_b_brw_")
"""Name parts of the geometry and browse products (whose ``.xml`` labels are no image's)."""


def time_token(name: str) -> str | None:
    """The ``YYYYMMDDTHHMMSSssss`` acquisition time in an OHRC file name, lower case."""
    found = _TIME_TOKEN.search(name)
    return found.group(0).lower() if found else None


def find_oat(label: ProductLabel) -> Path | None:
    """The product's orbit and attitude file: ``<stem>.oat`` beside the label, or the
    ``.oat`` of the same acquisition time beside it or in the download's miscellaneous
    folder."""
    named = label.label_path.with_suffix(".oat")
    if named.is_file():
        return named
    return _first_match(
        download_folders(label, "miscellaneous"), ("*.oat",), time_token(label.product_id)
    )


def download_folders(label: ProductLabel, area: str) -> list[Path]:
    """Folders that may hold the label's files of ``area``: the label's own, and the
    download's ``<area>/<level>/<day>/`` when the label lies in ``data/<level>/<day>/``."""
    folder = label.label_path.parent
    parts = folder.parts
    folders = [folder]
    if len(parts) >= 3 and parts[-3].lower() == DATA_AREA:
        folders.append(Path(*parts[:-3], area, parts[-2], parts[-1]))
    return folders


def find_ancillary(label: ProductLabel) -> dict[str, str]:
    """The product's ancillary files by kind (``ANCILLARY_KINDS``; absent kinds left out),
    as absolute paths. The ``.oat`` is the one ``find_oat`` chooses for the camera."""
    token = time_token(label.product_id)
    found: dict[str, str] = {}
    for kind, (area, patterns) in ANCILLARY_KINDS.items():
        path = (
            find_oat(label)
            if kind == "oat"
            else _first_match(download_folders(label, area), patterns, token)
        )
        if path is not None:
            found[kind] = str(path.resolve())
    return found


def _first_match(folders: list[Path], patterns: tuple[str, ...], token: str | None) -> Path | None:
    """The first file (sorted by name) in the first folder holding one that matches a
    pattern and carries the acquisition time ``token``."""
    if token is None:
        return None
    for folder in folders:
        if not folder.is_dir():
            continue
        matches = sorted(
            path
            for pattern in patterns
            for path in folder.glob(pattern)
            if path.is_file() and time_token(path.name) == token
        )
        if matches:
            return matches[0]
    return None


def is_ancillary_label(path: Path) -> bool:
    """Whether an ``.xml`` file is the label of an ancillary product (geometry lattice,
    browse image, ...), by its name or by its place in a download."""
    name = path.name.lower()
    parts = path.parent.parts
    in_area = len(parts) >= 3 and parts[-3].lower() in ANCILLARY_AREAS
    return in_area or any(token in name for token in ANCILLARY_NAME_TOKENS)
