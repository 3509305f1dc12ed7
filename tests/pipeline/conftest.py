"""Shared fixtures of the pipeline tests: label editing (``fixtures_dir`` is in
tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import pytest
from lxml import etree

from pipeline.formats.pds4 import PDS4_NAMESPACES

LabelEditor = Callable[[Path, Path, Mapping[str, str | None]], Path]


@pytest.fixture
def edit_label() -> LabelEditor:
    """Write a copy of a PDS4 label with edits: {XPath from the root: new text, or None to
    delete the element}; XPaths use the ``pds:`` and ``isda:`` prefixes. Returns the copy."""

    def edit(source: Path, target: Path, edits: Mapping[str, str | None]) -> Path:
        tree = etree.parse(str(source))
        for xpath, text in edits.items():
            found = tree.getroot().xpath(xpath, namespaces=PDS4_NAMESPACES)
            assert found, f"{xpath} not in {source.name}"
            for element in found:
                if text is None:
                    element.getparent().remove(element)
                else:
                    element.text = text
        tree.write(str(target), xml_declaration=True, encoding="UTF-8")
        return target

    return edit
