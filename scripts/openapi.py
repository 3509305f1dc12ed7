"""Write the server's OpenAPI document, from which the web front end's API types are
generated at build time (``make`` runs this, then ``npm run generate`` in web/).

Usage: python scripts/openapi.py OUT.json
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from server.api.app import create_app
from server.core.settings import Settings


def openapi_document() -> dict:
    """The application's OpenAPI document (an app on an empty data directory)."""
    with tempfile.TemporaryDirectory() as folder:
        app = create_app(Settings.from_env({}, data_dir=folder), worker=False)
        return app.openapi()


if __name__ == "__main__":
    out = Path(sys.argv[1])
    text = json.dumps(openapi_document(), indent=1, sort_keys=True) + "\n"
    if not out.is_file() or out.read_text() != text:  # unchanged: keep make's stamps
        out.write_text(text)
