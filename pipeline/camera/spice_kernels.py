"""SPICE kernels of Chandrayaan-2: discovery in any folder layout, a coverage index, and
loading only what one product needs (docs/cameras.md).

A kernels folder may be flat, ISIS's data area (``chandrayaan2/kernels/{ck,spk,fk,...}``),
or a meta-kernel (``.tm``). Binary SPK and CK files are indexed once by their coverage
(ephemeris seconds, TDB, per body or CK instrument); the index is kept in a JSON file keyed
by each kernel's path, size and modification time, so ingesting thousands of products opens
each kernel's coverage once and loads only the one or two SPK/CK files a product's time
needs. SPICE is global state: every use of the pool goes through ``loaded`` (one lock,
the pool cleared before and after).
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import spiceypy
from spiceypy.utils.exceptions import SpiceyError

from pipeline.errors import CameraError
from pipeline.fileio import atomic_output
from pipeline.timeutil import et_to_utc

SHIPPED = Path(__file__).with_name("kernels")
"""Text kernels the project ships (docs/cameras.md): leap seconds, IAU planetary constants,
the Chandrayaan-2 frames kernel, the OHRC instrument kernel and the USGS OHRC addendum."""
SHIPPED_KERNELS = tuple(
    SHIPPED / name
    for name in (
        "naif0012.tls",
        "pck00010.tpc",
        "ch2_v01.tf",
        "ch2_ohr_v01.ti",
        "ohrcAddendum001.ti",
    )
)

SPACECRAFT = "CHANDRAYAAN-2"
SPACECRAFT_ID = -152
ORBITER_FRAME = "CH2_ORBITER"
ORBITER_CK_ID = -152001
TEXT_KINDS = {".tls": "lsk", ".tpc": "pck", ".tf": "fk", ".ti": "ik", ".tsc": "sclk"}
BINARY_KINDS = {".bsp": "spk", ".bc": "ck", ".bpc": "pck"}
INDEX_VERSION = 1
PAD_S = 600.0
"""Kernels whose coverage comes within this many seconds of an image are loaded with it:
light-time corrections read the Sun's state about 500 s before the image."""

_POOL = threading.RLock()


@dataclass(frozen=True)
class Coverage:
    """One object's coverage in one binary kernel: [start, stop] ephemeris seconds (TDB)."""

    object_id: int
    start: float
    stop: float


@dataclass(frozen=True)
class Kernel:
    """One kernel file: its kind (lsk, pck, fk, ik, sclk, spk, ck) and, for binary SPK and
    CK files, the coverage of each object (body or CK instrument)."""

    path: Path
    kind: str
    coverage: tuple[Coverage, ...] = ()

    def covers(self, object_id: int, start: float, stop: float) -> bool:
        """Whether one interval of this kernel holds [start, stop] for ``object_id``."""
        return any(
            c.object_id == object_id and c.start <= start and c.stop >= stop for c in self.coverage
        )

    def touches(self, start: float, stop: float) -> bool:
        """Whether any of its intervals comes within [start, stop]."""
        return any(c.start <= stop and c.stop >= start for c in self.coverage)


@contextmanager
def loaded(paths: Sequence[Path]) -> Iterator[None]:
    """The SPICE pool holding the shipped text kernels and then ``paths`` (later kernels
    override earlier ones), for the duration of the block; one block at a time."""
    with _POOL:
        spiceypy.kclear()
        try:
            for path in (*SHIPPED_KERNELS, *paths):
                _furnsh(path)
            yield
        finally:
            spiceypy.kclear()


def _furnsh(path: Path) -> None:
    try:
        spiceypy.furnsh(str(path))
    except SpiceyError as exc:
        raise CameraError(f"{path}: not a readable SPICE kernel ({spice_message(exc)})") from None


def spice_message(exc: SpiceyError) -> str:
    """SPICE's short and long message in one line (at most 400 characters)."""
    short, long = getattr(exc, "short", ""), getattr(exc, "long", "")
    text = f"{short} {long}" if short or long else str(exc)
    return " ".join(text.split())[:400]


class KernelSet:
    """The kernels of a folder or meta-kernel, with their coverage (see the module doc)."""

    def __init__(self, root: Path, kernels: Sequence[Kernel]):
        self.root = root
        self.kernels = tuple(kernels)

    @classmethod
    def open(cls, root: str | Path, index_path: Path | None = None) -> KernelSet:
        """Discover the kernels under ``root`` (a folder or a ``.tm`` meta-kernel); reuse the
        coverage kept in ``index_path`` for files unchanged since, and keep the new index
        there (written atomically). CameraError when the place holds no kernel."""
        root = Path(root).resolve()
        files = _meta_kernel_files(root) if root.is_file() else _folder_files(root)
        if not files:
            raise CameraError(
                f"{root}: no SPICE kernel found (expected .bsp, .bc, .tls, "
                ".tpc, .tf, .ti, .tsc files or a .tm meta-kernel)"
            )
        known = _read_index(index_path)
        kernels = [_kernel(path, known.get(_stamp(path)), files) for path in files]
        if index_path is not None:
            _write_index(index_path, kernels)
        return cls(root, kernels)

    def select(self, start: float, stop: float) -> list[Path]:
        """The kernels a product imaged over [start, stop] (ephemeris seconds) needs: every
        text kernel and each binary kernel whose coverage comes within ``PAD_S`` of it.
        CameraError naming what is missing when no kernel covers the spacecraft's position
        or the orbiter's attitude over the whole image."""
        needs = {
            "position": (SPACECRAFT_ID, "spk", f"{SPACECRAFT} ({SPACECRAFT_ID})"),
            "attitude": (ORBITER_CK_ID, "ck", f"{ORBITER_FRAME} ({ORBITER_CK_ID})"),
        }
        for what, (object_id, kind, name) in needs.items():
            if not any(k.kind == kind and k.covers(object_id, start, stop) for k in self.kernels):
                raise CameraError(
                    f"no {what} kernel in {self.root} covers {_utc_span(start, stop)} for {name}"
                )
        binary = [
            k.path for k in self.kernels if k.coverage and k.touches(start - PAD_S, stop + PAD_S)
        ]
        text = [k.path for k in self.kernels if k.kind in TEXT_KINDS.values()]
        return text + binary

    def counts(self) -> dict[str, int]:
        """How many kernels of each kind were found."""
        counts: dict[str, int] = {}
        for kernel in self.kernels:
            counts[kernel.kind] = counts.get(kernel.kind, 0) + 1
        return counts


def index_file(cache_dir: Path, root: str | Path) -> Path:
    """Where the coverage index of the kernels at ``root`` is kept under ``cache_dir``."""
    digest = hashlib.sha256(str(Path(root).resolve()).encode()).hexdigest()[:16]
    return Path(cache_dir) / "kernel-index" / f"{digest}.json"


def _kind(path: Path) -> str | None:
    suffix = path.suffix.lower()
    return TEXT_KINDS.get(suffix) or BINARY_KINDS.get(suffix)


def _folder_files(root: Path) -> list[Path]:
    """Kernel files under a folder, any depth, in a stable order (hidden entries skipped)."""
    if not root.is_dir():
        raise CameraError(f"{root}: kernels folder not found")
    found = []
    for folder, dirs, names in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found += [
            Path(folder) / n for n in sorted(names) if not n.startswith(".") and _kind(Path(n))
        ]
    return found


def _meta_kernel_files(path: Path) -> list[Path]:
    """The files a meta-kernel loads, as SPICE resolves its PATH_VALUES and symbols."""
    with _POOL:
        spiceypy.kclear()
        try:
            _furnsh(path)
            count = spiceypy.ktotal("ALL")
            files = [Path(spiceypy.kdata(i, "ALL")[0]) for i in range(count)]
        finally:
            spiceypy.kclear()
    return [f.resolve() for f in files if f.resolve() != path and _kind(f)]


def _stamp(path: Path) -> str:
    stat = path.stat()
    return f"{path}|{stat.st_size}|{stat.st_mtime_ns}"


def _kernel(path: Path, known: dict[str, Any] | None, files: Sequence[Path]) -> Kernel:
    """A kernel with its coverage, from the index when the file is unchanged."""
    kind = _kind(path) or ""
    if known is not None:
        return Kernel(path, kind, tuple(Coverage(*c) for c in known["coverage"]))
    if kind not in ("spk", "ck"):  # text kernels and binary PCKs: no coverage to index
        return Kernel(path, kind)
    return Kernel(path, kind, _coverage(path, kind, files))


def _coverage(path: Path, kind: str, files: Sequence[Path]) -> tuple[Coverage, ...]:
    """Coverage intervals of every object of one SPK or CK file (CK times need the clock
    and leap-second kernels, which are loaded from the same set)."""
    clocks = [f for f in files if _kind(f) == "sclk"]
    with loaded(clocks):
        try:
            if kind == "spk":
                objects = list(spiceypy.spkobj(str(path)))
                windows = {o: spiceypy.spkcov(str(path), o) for o in objects}
            else:
                objects = list(spiceypy.ckobj(str(path)))
                windows = {
                    o: spiceypy.ckcov(str(path), o, False, "INTERVAL", 0.0, "TDB") for o in objects
                }
        except SpiceyError as exc:
            raise CameraError(f"{path}: coverage not readable ({spice_message(exc)})") from None
    return tuple(
        Coverage(int(o), float(w[2 * i]), float(w[2 * i + 1]))
        for o, w in windows.items()
        for i in range(len(w) // 2)
    )


def _read_index(path: Path | None) -> dict[str, dict[str, Any]]:
    """The kept coverage index (stamp -> entry); empty when absent, old or unreadable."""
    if path is None or not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("version") != INDEX_VERSION:
        return {}
    return {entry["stamp"]: entry for entry in data.get("kernels", [])}


def _write_index(path: Path, kernels: Sequence[Kernel]) -> None:
    entries = [
        {
            "stamp": _stamp(k.path),
            "kind": k.kind,
            "coverage": [[c.object_id, c.start, c.stop] for c in k.coverage],
        }
        for k in kernels
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as stream:
        stream.write(json.dumps({"version": INDEX_VERSION, "kernels": entries}).encode())


def _utc_span(start: float, stop: float) -> str:
    """``2025-11-09T11:08:35 - 11:08:51`` for two ephemeris times (UTC, whole seconds)."""
    first, last = (f"{et_to_utc(t):%Y-%m-%dT%H:%M:%S}" for t in (start, stop))
    return f"{first} - {last[11:] if last[:10] == first[:10] else last}"
