"""The Dask settings of the clusters a job's tiles run on (``dask.yaml`` beside this module;
docs/architecture.md, Tiles). A module of its own, light to import: the job workers apply
the settings before they start a local cluster."""

from __future__ import annotations

import os
from pathlib import Path

DASK_SETTINGS = Path(__file__).resolve().with_name("dask.yaml")
"""The Dask settings of a job's clusters (``use_dask_settings``)."""


def use_dask_settings() -> None:
    """Apply ``DASK_SETTINGS`` in this process, so that the worker processes of a local
    cluster started afterwards get them (a ``dask worker`` reads the same file through
    ``DASK_CONFIG``). A variable the settings leave unset is also removed from this
    process's environment, which the workers inherit: a nanny started before may have
    set it there."""
    import dask
    import yaml

    settings = yaml.safe_load(DASK_SETTINGS.read_text())
    dask.config.update(dask.config.config, settings)
    for name, value in settings["distributed"]["nanny"]["pre-spawn-environ"].items():
        if value is None:
            os.environ.pop(name, None)
