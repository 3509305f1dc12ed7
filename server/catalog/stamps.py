"""File stamps: what ingest compares to tell an unchanged file from a changed one."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class FileStamp:
    """Size (bytes), modification time (ns) and, for small files, SHA-256 of a file."""

    size: int
    mtime_ns: int
    sha256: str | None = None

    @classmethod
    def of(cls, path: Path, hash_content: bool) -> FileStamp:
        stat = path.stat()
        digest = hashlib.sha256(path.read_bytes()).hexdigest() if hash_content else None
        return cls(stat.st_size, stat.st_mtime_ns, digest)
