"""User-supplied paths, resolved inside the folders the server may read (docs/architecture.md,
Data on disk).

Every endpoint that reads or serves a file names it through one of these functions, so the
same checks hold everywhere:

- text with a NUL byte, a component longer than ``MAX_COMPONENT_BYTES`` or a whole path
  longer than ``MAX_PATH_BYTES`` (UTF-8) is refused before the file system is touched;
- ``resolve_relative`` takes a path relative to a base folder (``check_relative_text`` checks
  such a path's text alone, e.g. a zip entry's name): an absolute path, a drive or
  backslash path, or a ``..`` component is refused;
- the path is resolved with symbolic links followed, and the result must lie inside the
  base folder (when there is one) and inside one of the allowed roots, so a link that
  points outside is refused like a path that does.

The checks apply to the text as the route receives it, after percent-decoding: a server
decodes ``%2e%2e%2f`` into ``../`` (refused), and a double-encoded ``%252e%252e%252f`` into
the literal name ``%2e%2e%2f``, an ordinary (absent) file name; never decoded again here.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path, PurePosixPath, PureWindowsPath

MAX_COMPONENT_BYTES = 255
"""Longest file or folder name (bytes, UTF-8), as on ext4 and most file systems."""
MAX_PATH_BYTES = 4096
"""Longest whole path (bytes, UTF-8), Linux's PATH_MAX."""


class PathRefused(ValueError):
    """A user-supplied path is malformed, absent, or leads outside the allowed folders."""


def check_path_text(text: str, what: str = "path") -> None:
    """Refuse NUL bytes and overlong paths or names (``what`` names the field in messages)."""
    if "\0" in text:
        raise PathRefused(f"{what} contains a NUL byte")
    if len(os.fsencode(text)) > MAX_PATH_BYTES:
        raise PathRefused(f"{what} is longer than {MAX_PATH_BYTES} bytes")
    for part in text.replace("\\", "/").split("/"):
        if len(os.fsencode(part)) > MAX_COMPONENT_BYTES:
            raise PathRefused(
                f"{what} has a name longer than {MAX_COMPONENT_BYTES} bytes ({part[:40]}...)"
            )


def is_inside(path: Path, roots: Sequence[Path]) -> bool:
    """Whether the resolved ``path`` lies in (or is) one of the resolved ``roots``."""
    return any(path.is_relative_to(root) for root in roots)


def resolve_inside(given: str | Path, roots: Sequence[Path], what: str = "path") -> Path:
    """An existing file or folder named by an absolute path (or one relative to the working
    directory, for the command line), resolved, and inside one of ``roots`` (resolved).

    Raises PathRefused naming the path and the allowed roots, with the same message for a
    path that does not exist and one outside the roots (a client learns nothing about the
    files outside). ``~`` is not expanded.
    """
    check_path_text(str(given), what)
    roots = [Path(root).resolve() for root in roots]
    try:
        path = Path(given).resolve()
        found = path.exists() and is_inside(path, roots)
    except (OSError, RuntimeError):  # a link loop, a name the system refuses
        found = False
    if not found:  # one answer whether it is missing or outside: no existence oracle
        allowed = ", ".join(map(str, roots)) or "none configured"
        raise PathRefused(
            f"{given}: no such file or folder, or it is outside the archive "
            f"roots and the data directory ({allowed}): check the path, add "
            "its folder to OHRC_ARCHIVE_ROOTS, or ingest it with the ohrc "
            "command"
        )
    return path


def check_relative_text(relative: str, what: str = "path") -> PurePosixPath:
    """``relative`` as a relative POSIX path that stays below its base folder: malformed
    text (``check_path_text``), an absolute path, a drive or backslash path, or a ``..``
    component raise PathRefused. Symbolic links are the caller's to check on disk."""
    check_path_text(relative, what)
    posix, windows = PurePosixPath(relative), PureWindowsPath(relative)
    if posix.is_absolute() or windows.is_absolute() or windows.drive or "\\" in relative:
        raise PathRefused(f"{what} {relative!r} must be relative (no leading / or drive)")
    if ".." in posix.parts:
        raise PathRefused(f"{what} {relative!r} may not contain '..'")
    return posix


def resolve_relative(relative: str, base: Path, roots: Sequence[Path], what: str = "path") -> Path:
    """The existing file ``relative`` names under the folder ``base``, which must
    stay inside ``base`` and one of ``roots`` once symbolic links are resolved.

    Raises PathRefused for an absolute path, a ``..`` component, malformed text, a missing
    file and a file outside.
    """
    posix = check_relative_text(relative, what)
    base = base.resolve()
    path = (base / posix).resolve()
    if not (path.is_relative_to(base) and is_inside(path, [r.resolve() for r in roots])):
        raise PathRefused(f"{what} {relative!r} leads outside {base.name} (symbolic link?)")
    if not path.is_file():
        raise PathRefused(f"{what} {relative!r}: no such file in {base.name}")
    return path
