"""Unpacking a download's zip (as PRADAN delivers it) into an archive root, for ingest.

``unpack_download(zip, root)`` makes ``<root>/<zip stem>/`` holding the zip's tree
(``data/``, ``geometry/``, ``miscellaneous/``, ``browse/``), atomically: every entry is
checked before anything is written, the tree is extracted into a hidden temporary folder
beside the target, each PDS4 image label's ``md5`` is checked against its image there, and
only then is the folder renamed into place. A refused zip leaves nothing behind.

Refused: an unreadable zip; an entry whose name is absolute, has a drive, a backslash or a
``..`` component, or is malformed (``server.core.paths.check_relative_text``); a symbolic link
or any entry that is neither a file nor a folder; a name given twice; a damaged entry (CRC);
an image whose MD5 differs from its label's.

The target folder carries ``.ohrc-unpacked.json`` (the zip's path, size and mtime): a zip
unpacked before and unchanged is not unpacked again; a changed one replaces its folder. A
folder of that name that was not unpacked here is never replaced.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import stat
import tempfile
import zipfile
import zlib
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from pipeline.errors import LabelError, OhrcError
from pipeline.formats.download import is_ancillary_label
from pipeline.formats.image import OhrcImage
from pipeline.formats.pds4 import read_label
from server.core.paths import PathRefused, check_relative_text, is_inside

log = logging.getLogger(__name__)

MARKER = ".ohrc-unpacked.json"
"""The file in an unpacked folder that names the zip it came from."""

Progress = Callable[[str], None]


class ZipRefused(OhrcError):
    """A download's zip is unreadable, unsafe, damaged, or its images fail their MD5."""


def is_zip(path: Path) -> bool:
    """Whether ``path`` is a file named ``*.zip`` (a download to unpack)."""
    return path.suffix.lower() == ".zip" and path.is_file()


def unpack_download(zip_path: Path, root: Path, progress: Progress = log.info) -> Path:
    """The folder ``<root>/<zip stem>`` holding the zip's tree (module doc), unpacked now
    or before; ``progress`` gets one line per file. ZipRefused (nothing left behind)."""
    target = root / zip_path.stem
    stamp = _stamp(zip_path)
    if (target / MARKER).is_file():
        if _read_marker(target) == stamp:
            progress(f"{zip_path.name}: unpacked before in {target}")
            return target
    elif target.exists():
        raise ZipRefused(
            f"{zip_path}: {target} exists and was not unpacked from this zip: "
            "move it away, or ingest that folder"
        )
    root.mkdir(parents=True, exist_ok=True)
    temporary = Path(tempfile.mkdtemp(dir=root, prefix=f".{zip_path.stem}.", suffix=".partial"))
    try:
        _extract(zip_path, temporary, progress)
        _check_md5s(zip_path, temporary, progress)
        (temporary / MARKER).write_text(json.dumps(stamp))
        _move_into_place(temporary, target)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    progress(f"{zip_path.name}: unpacked into {target}")
    return target


def _stamp(zip_path: Path) -> dict[str, object]:
    status = zip_path.stat()
    return {"zip": str(zip_path.resolve()), "size": status.st_size, "mtime_ns": status.st_mtime_ns}


def _read_marker(folder: Path) -> dict[str, object] | None:
    try:
        return json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None


def _extract(zip_path: Path, into: Path, progress: Progress) -> None:
    """Check every entry (module doc), then write the files under ``into``."""
    try:
        with zipfile.ZipFile(zip_path) as archive:
            entries = archive.infolist()
            names = [_checked_name(zip_path, entry) for entry in entries]
            duplicates = sorted(name for name, count in Counter(names).items() if count > 1)
            if duplicates:
                raise ZipRefused(f"{zip_path}: entry {duplicates[0]!r} is given twice")
            files = [(entry, name) for entry, name in zip(entries, names) if not entry.is_dir()]
            for number, (entry, name) in enumerate(files, start=1):
                destination = into / name
                if not is_inside(destination.resolve(), [into.resolve()]):
                    raise ZipRefused(f"{zip_path}: entry {name!r} leads outside the folder")
                destination.parent.mkdir(parents=True, exist_ok=True)
                progress(f"{zip_path.name}: {number}/{len(files)} {name} ({entry.file_size} bytes)")
                with archive.open(entry) as source, destination.open("wb") as sink:
                    shutil.copyfileobj(source, sink, 1 << 20)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error) as exc:
        raise ZipRefused(f"{zip_path}: not a readable zip ({exc})") from None


def _checked_name(zip_path: Path, entry: zipfile.ZipInfo) -> str:
    """The entry's relative name; ZipRefused for unsafe names and non-file entries."""
    try:
        name = str(check_relative_text(entry.filename, "zip entry"))
    except PathRefused as exc:
        raise ZipRefused(f"{zip_path}: {exc}") from None
    kind = stat.S_IFMT(entry.external_attr >> 16)
    if stat.S_ISLNK(kind):
        raise ZipRefused(f"{zip_path}: entry {name!r} is a symbolic link")
    if kind and not (stat.S_ISREG(kind) or stat.S_ISDIR(kind)):
        raise ZipRefused(f"{zip_path}: entry {name!r} is neither a file nor a folder")
    return name


def _check_md5s(zip_path: Path, folder: Path, progress: Progress) -> None:
    """Check each PDS4 image label's MD5 against its image (labels that do not read, name
    no image present or state no MD5 are left to ingest, which reports them)."""
    for path in sorted(folder.rglob("*.xml")):
        if is_ancillary_label(path):
            continue
        try:
            label = read_label(path)
        except LabelError:
            continue
        relative = path.relative_to(folder)
        if (
            label.label_format != "pds4"
            or label.md5 is None
            or not (label.image_path and label.image_path.is_file())
        ):
            progress(f"{zip_path.name}: {relative}: MD5 not checked (no image or no md5)")
            continue
        try:
            with OhrcImage.open(label, verify_md5=True):
                pass
        except OhrcError as exc:
            raise ZipRefused(f"{zip_path}: {relative}: {exc}") from None
        progress(f"{zip_path.name}: {relative}: MD5 {label.md5} ok")


def _move_into_place(temporary: Path, target: Path) -> None:
    """Rename the unpacked folder to ``target``, replacing an earlier unpacking of it."""
    if not target.exists():
        os.rename(temporary, target)
        return
    old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
    os.rename(target, old / target.name)
    os.rename(temporary, target)
    shutil.rmtree(old, ignore_errors=True)
