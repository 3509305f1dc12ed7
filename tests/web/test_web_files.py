"""The app serves the built front end (web/dist) and, while it is missing, a page that says
how to build it, with the API and its docs working either way."""
from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

import server.api.app
from server.api.app import create_app
from server.core.settings import Settings, sqlite_url


def _client(tmp_path: Path) -> TestClient:
    data_dir = tmp_path / "data"
    return TestClient(create_app(Settings(data_dir=data_dir,
                                          database_url=sqlite_url(data_dir / "catalog.sqlite"))))


def test_missing_build_is_explained_then_served_once_built(tmp_path, monkeypatch):
    dist = tmp_path / "dist"
    monkeypatch.setattr(server.api.app, "WEB_DIR", dist)
    with _client(tmp_path) as client:
        page = client.get("/")
        assert page.status_code == 503
        assert "npm ci &amp;&amp; npm run build" in page.text
        assert client.get("/pair.html").status_code == 503
        assert client.get("/api/health").status_code == 200
        assert client.get("/docs").status_code == 200
        dist.mkdir()
        (dist / "index.html").write_text("<!doctype html><title>catalog</title>")
        (dist / "pair.html").write_text("<!doctype html><title>pair</title>")
        assert "catalog" in client.get("/").text
        assert "pair" in client.get("/pair.html").text
        assert client.get("/nothing.js").status_code == 404


def test_the_real_build_is_served(tmp_path, web_dist):
    with _client(tmp_path) as client:
        for page in ("/", "/pair.html", "/jobs.html"):
            answer = client.get(page)
            assert answer.status_code == 200
            assert '<main class="' in answer.text
        script = answer.text.split('src="')[1].split('"')[0]
        assert client.get(script).headers["content-type"].startswith("text/javascript")
