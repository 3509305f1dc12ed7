"""The README's screenshots: a page at 1440 x 900 (the window the issue's findings were
taken in), saved as PNG under docs/screenshots/."""
from __future__ import annotations

from pathlib import Path

from live import REPO_ROOT

DOCS_SCREENSHOTS = REPO_ROOT / "docs" / "screenshots"
WINDOW = {"width": 1440, "height": 900}


def docs_screenshot(page, name: str) -> Path:
    """Save what the 1440 x 900 window shows (not the full page) as docs/screenshots/NAME.png."""
    DOCS_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = DOCS_SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path
