"""The products table stores every field of the label record under the same name: the
table's columns are pinned by the migrations, the record (pipeline.formats.label) is the one
declaration of the label's fields, and this test keeps the two in step."""

from __future__ import annotations

from dataclasses import fields

from sqlalchemy import inspect

from pipeline.formats.label import ProductLabel
from server.api.schemas import ProductOut
from server.catalog.ingest import _LABEL_COLUMNS
from server.core.models import Product


def test_every_stored_label_field_has_its_column():
    columns = {column.key for column in inspect(Product).columns}
    assert set(_LABEL_COLUMNS) <= columns, set(_LABEL_COLUMNS) - columns
    stored = {f.name for f in fields(ProductLabel)} - {
        "product_id",
        "label_path",
        "corners",
        "missing",
    }
    assert set(_LABEL_COLUMNS) == stored


def test_the_product_answer_holds_every_label_field():
    assert set(_LABEL_COLUMNS) <= set(ProductOut.model_fields)
