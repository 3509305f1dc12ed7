"""The stages jobs run, in order, for the job form: each one's name, its folder in the job
folder, a one-line description taken from the pipeline's own docstrings, and its
parameters as JSON Schema (``pipeline.parameters``), from which the form is generated."""

from __future__ import annotations

import inspect
import re
import sys
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from pipeline.parameters import json_schema
from pipeline.stage import Stage
from server.api.deps import PipelineDep

router = APIRouter(prefix="/stages", tags=["jobs"])
_ARCHITECTURE_REFERENCE = re.compile(r"\s*\(docs/architecture\.md[^)]*\)")
_SENTENCE_END = re.compile(r"\.(\s|$)")


class PipelineStageOut(BaseModel):
    """One stage of the job pipeline."""

    name: str = Field(description="what the job's stages field names it by")
    folder: str = Field(description="its folder in the job folder, e.g. 10-crop")
    description: str = Field(description="what it does, in one sentence")
    parameters: dict[str, Any] = Field(
        description="its parameters as a JSON Schema object: type, default, range or "
        "choices, x-unit, x-advanced (folded away in the form), x-affects-output, "
        "x-derived (how a null default is derived)"
    )


def stage_description(stage: Stage) -> str:
    """The first sentence of the stage's own account of itself: the paragraph of its
    module's or its function's docstring that opens with ``Stage <name>:`` or ``The <name>
    stage:`` (else the function's, else the module's, first paragraph), without the
    opening, the references to docs/architecture.md and the reST literal marks; "" when
    there is none."""
    opening = re.compile(
        rf"^(Stage {re.escape(stage.name)}|The {re.escape(stage.name)} "
        r"stage)\s*:\s*"
    )
    module = sys.modules.get(stage.function.__module__)
    paragraphs = [
        doc.split("\n\n")[0]
        for doc in (inspect.getdoc(module), inspect.getdoc(stage.function))
        if doc
    ]
    fallback = paragraphs[-1] if paragraphs else ""
    text = next((p for p in paragraphs if opening.match(p)), fallback)
    text = _ARCHITECTURE_REFERENCE.sub("", opening.sub("", " ".join(text.split())))
    text = text.replace("``", "")
    end = _SENTENCE_END.search(text)
    sentence = text[: end.start() + 1] if end else text
    return sentence[:1].upper() + sentence[1:]


@router.get("", response_model=list[PipelineStageOut])
def list_stages(pipeline: PipelineDep) -> list[PipelineStageOut]:
    """The stages of the pipeline that jobs run, in the order they run, with their
    parameters; a job's ``stages`` names a range of them (``FIRST..LAST``)."""
    return [
        PipelineStageOut(
            name=stage.name,
            folder=stage.folder,
            description=stage_description(stage),
            parameters=json_schema(stage.settings),
        )
        for stage in pipeline.stages
    ]
