"""What a Dask worker of a job's cluster runs when it starts (``pipeline/dask.yaml``,
``distributed.worker.preload``; docs/architecture.md, Tiles): it imports the modules whose
functions the stages map over tiles, so that a job's first tasks on a fresh worker do not
wait for them (1.1 s with the page cache warm, about 2 s cold, measured on 2026-12-25),
and a local cluster's workers import them side by side while the cluster starts."""

from __future__ import annotations

import importlib

TILE_WORK_MODULES = (
    "pipeline.stages.crop",
    "pipeline.stages.match",
    "pipeline.stages.stereo",
    "pipeline.stages.triangulate",
    "pipeline.stages.tiled_grid",
    "pipeline.stages.align",
)
"""The modules of the functions that ``pipeline.stages.tiles`` maps over Dask."""

for _module in TILE_WORK_MODULES:
    importlib.import_module(_module)
