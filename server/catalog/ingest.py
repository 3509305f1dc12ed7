"""Catalog ingestion: scan archive folders, record products, cameras and reference DTMs.

What is read:

- ``*.xml`` and ``*.lbl`` are labels (``pipeline.formats.pds4.read_label``). Only PDS4 products are
  catalogued; an ISIS cube label is reported as skipped. The labels of a download's
  geometry and browse products (``pipeline.formats.download.is_ancillary_label``) are not read.
- A product's ancillary files in a download (``pipeline.formats.download.find_ancillary``: its
  ``.oat`` and ``.oath``, its longitude/latitude lattice, its browse image) are recorded
  with it.
- A product's camera is ``<id>.json`` or ``<id>_isd.json`` next to its label. A camera that
  fails to load or belongs to another image is an error line for the camera file, while the
  product is still catalogued, with camera status ``invalid: <reason>``. A product without
  one gets a camera built from SPICE kernels or its ``.oat`` file when ingest is given a
  ``server.catalog.product_camera.CameraBuilder``; one that gets none is catalogued with camera
  source ``label``, its label's report line saying why and how to give it one. A valid
  camera is checked against the download's lattice (``server.catalog.product_camera``).
- A product's image (the IMG its label names) may be missing: the product is catalogued with
  image status "image missing". An image that disagrees with its label is an error and the
  product is not catalogued (nor changed, if it already was).
- Every file of a product (label, image, ISD, ancillary files) must resolve inside the
  roots given (``server.core.file_access``): one that leads outside, through a symbolic link,
  is an error line naming it and the product is not catalogued (nor changed); nothing
  outside is read or hashed.
- ``*.tif`` / ``*.tiff`` are reference DTMs (``pipeline.formats.dtm.read_dtm_info``).
- A ``*.zip`` named on its own is a download: it is unpacked into the archive root given
  (``server.catalog.unpack``, MD5s checked, unsafe entries refused) and the folder is ingested; a
  refused zip is an error line of kind "archive". Zips inside folders are not unpacked.
- Other files are ignored, unless named on their own.

A product added or updated gets its stereo pairs with its spatial neighbours recomputed
(``server.catalog.pairs.update_pairs_for``) in its own transaction. Given a browse folder, a
catalogued product with an 8-bit image also gets its browse pyramid (``server.catalog.browse``),
built when missing or stale (so re-ingesting builds those of products catalogued before);
a pyramid that cannot be built is an error line, the product stays catalogued.

Each product or DTM is one transaction, together with its report lines stored as ingestion
events; a bad file changes nothing else. Re-ingesting reports "unchanged" when the label and
the ISD beside it have the same path and SHA-256, the image the same path, size and mtime,
the ancillary files the same paths, and a built camera (or its absence) is current
(``server.catalog.product_camera.camera_is_current``) (DTMs: size and mtime; images and DTMs are too
large to hash at every scan).
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, fields
from functools import partial
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from pipeline.camera import find_isd
from pipeline.errors import ImageError, OhrcError
from pipeline.formats.download import find_ancillary, is_ancillary_label
from pipeline.formats.dtm import read_dtm_info
from pipeline.formats.image import OhrcImage
from pipeline.formats.label import Corner, ProductLabel
from pipeline.formats.pds4 import read_label
from pipeline.geometry.geodesy import lonlat_bbox
from server.catalog.browse import ensure_pyramid
from server.catalog.checks import NO_CAMERA_FILE, camera_advice
from server.catalog.pairs import update_pairs_for
from server.catalog.product_camera import (
    CameraBuilder,
    camera_is_current,
    camera_summary,
    catalogue_camera,
)
from server.catalog.stamps import FileStamp
from server.catalog.unpack import Progress, ZipRefused, is_zip, unpack_download
from server.core.file_access import FileRefused, check_product
from server.core.models import Camera, IngestionEvent, Product, ReferenceDtm, utc_now
from server.core.paths import PathRefused, is_inside, resolve_inside

log = logging.getLogger(__name__)

ISIS_SKIPPED = "ISIS cube label; ingest the PDS4 product"
NOT_INGESTIBLE = "not a PDS4/ISIS label (.xml, .lbl) or a GeoTIFF DTM (.tif, .tiff)"
OUTSIDE_ROOTS = "resolves outside the archive roots (symbolic link?): not read"
_CATALOGUED = frozenset({"added", "updated", "unchanged"})
_LABEL_COLUMNS = tuple(
    f.name
    for f in fields(ProductLabel)
    if f.name not in {"product_id", "label_path", "corners", "missing"}
)
"""ProductLabel fields stored as-is in the products table, under the same name."""


@dataclass(frozen=True)
class ReportLine:
    """The outcome for one file: kind "label", "image", "camera", "dtm", "archive" (a zip)
    or "file"; status "added", "updated", "unchanged", "skipped" or "error"."""

    path: str
    kind: str
    status: str
    product_id: str | None = None
    message: str = ""


@dataclass
class IngestReport:
    """Every report line of one ingestion, in scan order."""

    lines: list[ReportLine] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        """Number of lines per status."""
        return dict(Counter(line.status for line in self.lines))

    @property
    def errors(self) -> list[ReportLine]:
        """The lines whose status is "error"."""
        return [line for line in self.lines if line.status == "error"]


IngestPathError = PathRefused
"""A path given to ingest is malformed, does not exist or lies outside the allowed roots."""


@dataclass(frozen=True)
class ProductFiles:
    """The files of one product as found on disk; ``image`` is None when it is missing, the
    ISD is the one beside the label, ``ancillary`` its download's files by kind
    (``pipeline.formats.download.ANCILLARY_KINDS``)."""

    label_path: Path
    label: FileStamp
    image_path: Path | None
    image: FileStamp | None
    isd_path: Path | None
    isd: FileStamp | None
    ancillary: dict[str, str] = field(default_factory=dict)

    @classmethod
    def find(cls, label: ProductLabel) -> ProductFiles:
        image_path = label.image_path
        isd_path = find_isd(label)
        return cls(
            label_path=label.label_path,
            label=FileStamp.of(label.label_path, hash_content=True),
            image_path=image_path,
            image=(
                FileStamp.of(image_path, hash_content=False)
                if image_path and image_path.is_file()
                else None
            ),
            isd_path=isd_path,
            isd=FileStamp.of(isd_path, hash_content=True) if isd_path else None,
            ancillary=find_ancillary(label),
        )

    def fingerprint(self) -> tuple:
        """What decides "unchanged", with a built camera's currency: compare with
        ``stored_fingerprint``."""
        image = (self.image.size, self.image.mtime_ns) if self.image else None
        isd = (str(self.isd_path), self.isd.sha256) if self.isd else None
        return (
            str(self.label_path),
            self.label.sha256,
            _str(self.image_path),
            image,
            isd,
            self.ancillary,
        )


def stored_fingerprint(row: Product) -> tuple:
    """The fingerprint of a catalogued product, as ``ProductFiles.fingerprint`` builds it."""
    image = (row.image_size, row.image_mtime_ns) if row.image_size is not None else None
    camera = row.camera
    isd = (camera.isd_path, camera.sha256) if camera and camera.source == "isd" else None
    return (row.label_path, row.label_sha256, row.image_path, image, isd, row.ancillary or {})


def ingest_paths(
    session: Session,
    paths: Iterable[str | Path],
    roots: Sequence[str | Path],
    *,
    browse_dir: Path | None = None,
    cameras: CameraBuilder | None = None,
    unpack_root: Path | None = None,
    progress: Progress | None = None,
    max_files: int | None = None,
) -> IngestReport:
    """Ingest files and folders (recursively) into the catalog; one line per file read.
    With ``browse_dir`` (``server.catalog.browse.browse_folder(data_dir)``), every catalogued
    product with an 8-bit image gets its browse pyramid there, unless it is current. With
    ``cameras``, products without an ISD beside their label get one built. A zip is
    unpacked into ``unpack_root`` (which must lie inside ``roots``) first, ``progress``
    (default: the log) getting a line per file. With ``max_files``, at most that many
    labels and DTMs are read: a "skipped" line names the first one left, and says so.

    Raises IngestPathError, before any change, when a path does not exist or is not inside
    one of ``roots``.
    """
    resolved_roots = [Path(root).resolve() for root in roots]
    targets = [resolve_inside(given, resolved_roots) for given in paths]
    report = IngestReport()
    folders = []
    for target in targets:
        if not is_zip(target):
            folders.append(target)
            continue
        try:
            if unpack_root is None:
                raise ZipRefused(f"{target}: no archive root to unpack the download into")
            folders.append(unpack_download(target, Path(unpack_root), progress or log.info))
        except (ZipRefused, OSError) as exc:
            report.lines.extend(
                _record(session, [ReportLine(str(target), "archive", "error", message=str(exc))])
            )
    read = 0
    for path, named in _scan(folders):
        if max_files is not None and _handler(path)[1] is not None:
            if read == max_files:
                report.lines.extend(
                    _record(
                        session,
                        [
                            ReportLine(
                                str(path),
                                "file",
                                "skipped",
                                message=(
                                    "not read, nor the files after it: one request ingests "
                                    f"at most {max_files:,} files; ingest again (catalogued "
                                    "files are skipped quickly), name narrower folders, or "
                                    "use `ohrc ingest`"
                                ),
                            )
                        ],
                    )
                )
                break
            read += 1
        report.lines.extend(_ingest_file(session, path, named, resolved_roots, browse_dir, cameras))
    return report


def _scan(targets: Sequence[Path]) -> Iterator[tuple[Path, bool]]:
    """Each file once, in sorted order per target, flagged True when named on its own."""
    seen: set[Path] = set()
    for target in targets:
        files = [target] if target.is_file() else sorted(filter(Path.is_file, target.rglob("*")))
        for path in files:
            if path not in seen:
                seen.add(path)
                yield path, path == target


def _ingest_file(
    session: Session,
    path: Path,
    named: bool,
    roots: Sequence[Path],
    browse_dir: Path | None = None,
    cameras: CameraBuilder | None = None,
) -> list[ReportLine]:
    """Ingest one file in its own transaction and record its report lines as events."""
    kind, handler = _handler(path)
    if handler is None:
        return [ReportLine(str(path), "file", "skipped", message=NOT_INGESTIBLE)] if named else []
    if kind == "label":
        handler = partial(ingest_label, cameras=cameras, roots=roots)
    if not is_inside(path.resolve(), roots):
        lines = [ReportLine(str(path), kind, "skipped", message=OUTSIDE_ROOTS)]
    else:
        try:
            lines = handler(session, path.resolve())
            if browse_dir is not None and kind == "label":
                lines += _pyramid_lines(session, lines[0], browse_dir)
        except (OhrcError, OSError) as exc:
            session.rollback()
            lines = [ReportLine(str(path), kind, "error", message=str(exc))]
    return _record(session, lines)


def _record(session: Session, lines: list[ReportLine]) -> list[ReportLine]:
    """Store report lines as ingestion events, commit the transaction, log them."""
    now = utc_now()
    session.add_all(IngestionEvent(time=now, **asdict(line)) for line in lines)
    session.commit()
    for line in lines:
        log.log(
            logging.WARNING if line.status == "error" else logging.INFO,
            "%s %s %s %s",
            line.status,
            line.kind,
            line.path,
            line.message,
        )
    return lines


def _pyramid_lines(session: Session, line: ReportLine, browse_dir: Path) -> list[ReportLine]:
    """Build the browse pyramid of the product a label line catalogued, unless it is
    current; an error line when it cannot be built (the product stays catalogued)."""
    row = session.get(Product, line.product_id) if line.status in _CATALOGUED else None
    if (
        row is None
        or row.image_status != "ok"
        or row.image_path is None
        or row.data_type != "UnsignedByte"
    ):
        return []
    try:
        ensure_pyramid(row, browse_dir, Path(row.label_path))
    except (OhrcError, OSError) as exc:
        return [
            ReportLine(row.image_path, "image", "error", row.id, f"browse pyramid not built: {exc}")
        ]
    return []


def _handler(path: Path) -> tuple[str, Callable[..., list[ReportLine]] | None]:
    """The kind of file and the function that ingests it (None: not ingested), called with
    the session and the path (``ingest_label`` also takes the roots and cameras)."""
    name = path.name.lower()
    if name.endswith(".xml") and is_ancillary_label(path):  # geometry, browse products
        return "file", None
    if name.endswith((".xml", ".lbl")) and not name.endswith(".aux.xml"):  # GDAL sidecars
        return "label", ingest_label
    if name.endswith((".tif", ".tiff")):
        return "dtm", ingest_dtm
    return "file", None


def ingest_label(
    session: Session,
    path: Path,
    cameras: CameraBuilder | None = None,
    *,
    roots: Sequence[Path] = (),
) -> list[ReportLine]:
    """Catalogue the product of a PDS4 label, with its camera (built by ``cameras`` when
    it has no ISD beside its label); ISIS cube labels are skipped. A product whose image,
    ISD or ancillary files lead outside ``roots`` is not catalogued (nor changed), before
    any of them is read (``server.core.file_access``)."""
    label = read_label(path)
    if label.label_format != "pds4":
        return [ReportLine(str(path), "label", "skipped", label.product_id, ISIS_SKIPPED)]
    row = session.get(Product, label.product_id)
    if row is not None and row.label_path != str(path) and Path(row.label_path).exists():
        message = f"product {row.id} is already catalogued from {row.label_path}"
        return [ReportLine(str(path), "label", "skipped", row.id, message)]
    try:
        check_product(label, roots)
    except FileRefused as exc:
        return refused_product(label, path, exc)
    files = ProductFiles.find(label)
    camera_current = row is not None and camera_is_current(row.camera, files.ancillary, cameras)
    if (
        row is not None
        and files.fingerprint() == stored_fingerprint(row)
        and (files.isd is not None or camera_current)
    ):
        return product_lines(row, "unchanged")
    if files.image is not None:
        try:
            with OhrcImage.open(label):
                pass
        except ImageError as exc:
            return [
                ReportLine(str(files.image_path), "image", "error", label.product_id, str(exc)),
                ReportLine(
                    str(path),
                    "label",
                    "error",
                    label.product_id,
                    "not catalogued: its image disagrees with the label",
                ),
            ]
    status = "added" if row is None else "updated"
    keep_camera = row is not None and camera_current and row.label_sha256 == files.label.sha256
    row = row or Product(id=label.product_id, ingested_at=utc_now())
    fill_product(row, label, files)
    camera = row.camera or Camera()  # updated in place: product_id is unique
    catalogue_camera(
        camera, label, files.isd_path, files.isd, files.ancillary, cameras, keep=keep_camera
    )
    row.camera = camera
    session.add(row)
    update_pairs_for(session, row)  # same transaction: neighbours only
    return product_lines(row, status)


def refused_product(label: ProductLabel, path: Path, exc: FileRefused) -> list[ReportLine]:
    """The report lines of a product refused because one of its files leads outside."""
    kind = exc.kind if exc.kind in ("image", "camera") else "file"
    return [
        ReportLine(exc.path, kind, "error", label.product_id, str(exc)),
        ReportLine(
            str(path),
            "label",
            "error",
            label.product_id,
            f"not catalogued: its {exc.kind} file leads outside the archive roots "
            "and the data directory, or is missing",
        ),
    ]


def fill_product(row: Product, label: ProductLabel, files: ProductFiles) -> None:
    """Copy the label, footprint, file stamps and ancillary files into a products row (the
    camera is ``server.catalog.product_camera.catalogue_camera``'s)."""
    for name in _LABEL_COLUMNS:
        setattr(row, name, getattr(label, name))
    row.label_path = str(label.label_path)
    row.missing = list(label.missing)
    row.footprint_geojson = footprint_geojson(label.corners)
    row.set_bbox(
        lonlat_bbox([c.lon for c in label.corners], [c.lat for c in label.corners])
        if label.corners
        else None
    )
    row.image_path = _str(files.image_path)
    row.image_status = "ok" if files.image else "image missing"
    row.image_size = files.image.size if files.image else None
    row.image_mtime_ns = files.image.mtime_ns if files.image else None
    row.label_size, row.label_mtime_ns = files.label.size, files.label.mtime_ns
    assert files.label.sha256 is not None  # ProductFiles.find hashes the label
    row.label_sha256 = files.label.sha256
    row.ancillary = files.ancillary or None
    row.updated_at = utc_now()


def product_lines(row: Product, status: str) -> list[ReportLine]:
    """Report lines of a catalogued product: its label, image and camera files.

    A product without a camera says on its label's line why and how to give it one. The
    camera's line gives its source and geolocation check; an invalid camera is an "error"
    line when just recorded, "unchanged" on later scans.
    """
    notes = (
        []
        if row.image_status == "ok"
        else [f"image missing: {row.image_path or 'the label names no file'}"]
    )
    camera = row.camera
    if camera is None or camera.isd_path is None:
        reason = camera.status if camera else NO_CAMERA_FILE
        notes.append(f"{reason}; {camera_advice(row.label_path)}")
    lines = [ReportLine(row.label_path, "label", status, row.id, "; ".join(notes))]
    if row.image_status == "ok" and row.image_path is not None:
        lines.append(ReportLine(row.image_path, "image", status, row.id))
    if camera is not None and camera.isd_path is not None:
        ok = camera.status == "ok"
        camera_status = status if ok or status == "unchanged" else "error"
        lines.append(
            ReportLine(camera.isd_path, "camera", camera_status, row.id, camera_summary(camera))
        )
    return lines


def footprint_geojson(corners: Sequence[Corner] | None) -> str | None:
    """GeoJSON Polygon of the footprint (lon, lat degrees), closed, with longitudes continuous
    from the first corner (values may pass 360 or fall below 0 across the seam)."""
    if corners is None:
        return None
    first = corners[0].lon
    ring = [[first + (c.lon - first + 180.0) % 360.0 - 180.0, c.lat] for c in corners]
    return json.dumps({"type": "Polygon", "coordinates": [[*ring, ring[0]]]})


def ingest_dtm(session: Session, path: Path) -> list[ReportLine]:
    """Record a reference DTM GeoTIFF (unchanged when its size and mtime are)."""
    stamp = FileStamp.of(path, hash_content=False)
    row = session.scalar(select(ReferenceDtm).where(ReferenceDtm.path == str(path)))
    if row is not None and (row.size, row.mtime_ns) == (stamp.size, stamp.mtime_ns):
        return [ReportLine(str(path), "dtm", "unchanged")]
    info = read_dtm_info(path)
    status = "added" if row is None else "updated"
    row = row or ReferenceDtm(path=str(path), ingested_at=utc_now())
    row.crs_wkt = info.crs_wkt
    row.left, row.bottom, row.right, row.top = info.bounds
    row.resolution_x, row.resolution_y = info.resolution
    row.width, row.height, row.nodata_fraction = info.width, info.height, info.nodata_fraction
    row.size, row.mtime_ns = stamp.size, stamp.mtime_ns
    row.set_bbox(info.lonlat)
    session.add(row)
    return [ReportLine(str(path), "dtm", status)]


def _str(path: Path | None) -> str | None:
    return None if path is None else str(path)
