"""The ``ohrc`` command line, run as a subprocess on real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from sqlalchemy import func, select

from server.cli import main
from server.core.db import make_engine
from server.core.models import Base
from server.core.settings import sqlite_url
from tests.conftest import ISD_START, ISD_STOP, KERNELS, REPO_ROOT, MakeProduct
from tests.server.test_download_ingest import make_download, zip_tree


def ohrc(*args: str) -> subprocess.CompletedProcess[str]:
    """Run ``python -m server.cli ARGS`` from the repository root."""
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def table_rows(data_dir: Path) -> dict[str, int]:
    engine = make_engine(sqlite_url(data_dir / "catalog.sqlite"))
    with engine.connect() as connection:
        counts = {
            name: connection.scalar(select(func.count()).select_from(table))
            for name, table in Base.metadata.tables.items()
        }
    engine.dispose()
    return counts


def test_ingest_real_fixtures_as_json_twice(fixtures_dir: Path, tmp_path: Path):
    data_dir = tmp_path / "data"
    first = ohrc("ingest", str(fixtures_dir), "--data-dir", str(data_dir), "--json")
    assert first.returncode == 0, first.stderr
    lines = {Path(line["path"]).name: line for line in json.loads(first.stdout)["lines"]}
    pds4 = {name: line for name, line in lines.items() if name.endswith(".xml")}
    assert len(pds4) == 2
    for line in pds4.values():
        assert line["status"] == "added" and line["message"].startswith("image missing: ")
    isis = [line for name, line in lines.items() if name.endswith(".lbl")]
    assert len(isis) == 2
    assert {(line["status"], line["message"]) for line in isis} == {
        ("skipped", "ISIS cube label; ingest the PDS4 product")
    }
    assert len(lines) == 4  # kernels and the ISD of the ISIS label are not reported
    for line in pds4.values():  # 2024 products: no kernels given, no .oat file
        assert "no camera file beside the label" in line["message"]
        assert "ohrc ingest PATH --kernels DIR" in line["message"]
    rows = table_rows(data_dir)
    assert rows["products"] == 2 and rows["cameras"] == 2  # both "label": none built

    second = ohrc("ingest", str(fixtures_dir), "--data-dir", str(data_dir), "--json")
    assert second.returncode == 0, second.stderr
    report = json.loads(second.stdout)
    statuses = {
        line["status"]
        for line in report["lines"]
        if line["kind"] == "label" and line["path"].endswith(".xml")
    }
    assert statuses == {"unchanged"}
    after = table_rows(data_dir)
    assert after.pop("ingestion_events") == 2 * rows.pop("ingestion_events")
    assert after == rows


def test_table_output_and_exit_status_on_failure(tmp_path: Path):
    archive = tmp_path / "archive"
    archive.mkdir()
    (archive / "broken.xml").write_text("<oops")
    result = ohrc("ingest", str(archive), "--data-dir", str(tmp_path / "data"))
    assert result.returncode == 1
    assert result.stdout.splitlines()[0].split() == ["STATUS", "KIND", "PRODUCT", "PATH", "MESSAGE"]
    assert "broken.xml" in result.stdout and "malformed XML" in result.stdout
    assert result.stderr.strip().splitlines()[-1] == (
        "ohrc ingest: 1 of 1 files failed (see the report)"
    )


def test_missing_path_is_a_one_line_failure(tmp_path: Path):
    result = ohrc("ingest", str(tmp_path / "absent"), "--data-dir", str(tmp_path / "data"))
    assert result.returncode == 2
    assert result.stdout == ""
    message = result.stderr.strip()
    assert message.startswith(f"ohrc ingest: {tmp_path / 'absent'}: no such file or folder")
    assert "\n" not in message


def test_synth_tiny_archive_is_ingested_whole(tmp_path: Path):
    out = tmp_path / "synthetic"
    synth = ohrc("synth", str(out), "--preset", "tiny", "--json")
    assert synth.returncode == 0, synth.stderr
    manifest = json.loads(synth.stdout)
    assert manifest["scenario"] == "tiny" and len(manifest["images"]) == 3
    ingest = ohrc("ingest", str(out / "archive"), "--data-dir", str(tmp_path / "data"), "--json")
    assert ingest.returncode == 0, ingest.stderr
    lines = json.loads(ingest.stdout)["lines"]
    added = {(line["kind"], line["status"]) for line in lines}
    assert added == {("label", "added"), ("image", "added"), ("camera", "added"), ("dtm", "added")}
    assert sum(line["kind"] == "label" for line in lines) == 3


def test_synth_refuses_an_unknown_preset(tmp_path: Path):
    result = ohrc("synth", str(tmp_path / "x"), "--preset", "huge")
    assert result.returncode == 2
    assert result.stderr == (
        "ohrc synth: unknown preset 'huge': choose one of tiny, demo, paper, strip\n"
    )
    assert not (tmp_path / "x").exists()


def test_ingest_builds_the_pairs_of_a_catalog_made_before_pairs(tmp_path: Path):
    from pipeline.synthetic.archive import build_archive
    from pipeline.synthetic.presets import tiny

    build_archive(tiny(), tmp_path / "synthetic")
    data_dir = tmp_path / "data"
    archive = str(tmp_path / "synthetic" / "archive")
    assert ohrc("ingest", archive, "--data-dir", str(data_dir)).returncode == 0
    assert table_rows(data_dir)["pairs"] == 3
    engine = make_engine(sqlite_url(data_dir / "catalog.sqlite"))
    with engine.begin() as connection:  # as an older catalog: products, no pairs
        connection.execute(Base.metadata.tables["pairs"].delete())
    engine.dispose()
    assert ohrc("ingest", archive, "--data-dir", str(data_dir)).returncode == 0
    assert table_rows(data_dir)["pairs"] == 3


def test_ingest_with_kernels_builds_the_cameras(tmp_path: Path, make_product: MakeProduct, capsys):
    archive, data_dir = tmp_path / "archive", tmp_path / "data"
    label = make_product(archive, 100, 100, start=ISD_START, stop=ISD_STOP, level="raw")
    status = main(
        ["ingest", str(archive), "--data-dir", str(data_dir), "--kernels", str(KERNELS), "--json"]
    )
    printed = capsys.readouterr()
    assert status == 0, printed.err
    cameras = [line for line in json.loads(printed.out)["lines"] if line["kind"] == "camera"]
    assert [line["path"] for line in cameras] == [
        str(data_dir / "cameras" / f"{label.stem}_isd.json")
    ]
    assert cameras[0]["message"].startswith("built from SPICE kernels; line time 162.1 us")
    assert list((data_dir / "kernel-index").glob("*.json"))  # the coverage, kept

    status = main(
        ["ingest", str(archive), "--data-dir", str(data_dir), "--kernels", str(tmp_path / "absent")]
    )
    assert status == 2
    assert capsys.readouterr().err.startswith(
        f"ohrc ingest: {tmp_path / 'absent'}: kernels folder not found"
    )


def test_ingest_of_a_download_zip_unpacks_it_into_the_data_directory(
    tmp_path: Path, make_product: MakeProduct, capsys
):
    make_download(tmp_path / "tree", make_product)
    zip_path = zip_tree(tmp_path / "tree", tmp_path / "download.zip")
    data_dir = tmp_path / "data"
    status = main(["ingest", str(zip_path), "--data-dir", str(data_dir), "--kernels", str(KERNELS)])
    printed = capsys.readouterr()
    assert status == 0, printed.err
    assert "download.zip: 1/8 browse/raw/20251109/" in printed.err  # progress, per file
    assert "added   camera" in printed.out and "geolocation against the lattice" in printed.out
    assert (data_dir / "archive" / "download" / "data").is_dir()
