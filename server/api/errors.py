"""What the OpenAPI schema says about the error answers every API route can give.

Routes refuse a request with an HTTP 4xx whose JSON body is ``{"detail": "<what is wrong
and what to do>"}`` (``ErrorOut``); FastAPI's own validation answers 422 with a list of
field errors (``HTTPValidationError``), and routes that check a value themselves answer 422
with a message. ``install_error_answers`` declares both in the schema of every ``/api``
operation (a ``4XX`` response, a 503 when the server is busy, and a 422 that is either
form), so that clients and the
schema-driven tests know every answer they can get, and answers 422 when a number of the
request is out of the range the database stores (an id past 64 bits: SQLite raises
OverflowError, PostgreSQL a DataError), whichever route met it.
"""

from __future__ import annotations

import functools
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy.exc import DataError


class ErrorOut(BaseModel):
    """An error answer: what is wrong with the request and how to fix it."""

    detail: str = Field(description="what is wrong, and what to do about it")


_ERROR_REF = {"$ref": "#/components/schemas/ErrorOut"}


def install_error_answers(app: FastAPI) -> None:
    """Answer out-of-range values with 422, and declare the error answers in the OpenAPI
    schema of every ``/api`` operation."""
    app.add_exception_handler(OverflowError, _out_of_range)
    app.add_exception_handler(DataError, _out_of_range)
    plain = app.openapi

    @functools.cache
    def openapi() -> dict[str, Any]:
        schema = plain()
        schema.setdefault("components", {}).setdefault("schemas", {})["ErrorOut"] = (
            ErrorOut.model_json_schema()
        )
        for path, operations in schema.get("paths", {}).items():
            for operation in operations.values() if path.startswith("/api/") else ():
                _declare(operation.setdefault("responses", {}))
        return schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's way to amend the schema


async def _out_of_range(_request: Request, exc: Exception) -> JSONResponse:
    reason = getattr(exc, "orig", exc)  # the driver's own message, without the SQL
    return JSONResponse(
        status_code=422,
        content={
            "detail": (
                f"a value of the request is out of the range the catalog stores ({reason}): "
                "ids and counts are 64-bit integers at most"
            )
        },
    )


def _declare(responses: dict[str, Any]) -> None:
    """Add the 4XX message answer and let a 422 be either a field list or a message."""
    responses.setdefault(
        "4XX",
        {
            "description": "the request cannot be served: `detail` says why and what to fix",
            "content": {"application/json": {"schema": _ERROR_REF}},
        },
    )
    responses.setdefault(
        "503",
        {
            "description": "the server is busy (every rendering slot or database connection "
            "taken, or the stream limit reached): retry after `Retry-After` "
            "seconds (``server.core.admission``)",
            "content": {"application/json": {"schema": _ERROR_REF}},
        },
    )
    unprocessable = responses.get("422", {}).get("content", {}).get("application/json")
    if unprocessable is not None and "anyOf" not in unprocessable["schema"]:
        unprocessable["schema"] = {"anyOf": [unprocessable["schema"], _ERROR_REF]}
