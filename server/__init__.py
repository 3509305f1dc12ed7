"""OHRC DEM Studio web application (docs/architecture.md, Layers): ``core`` (settings, the
catalog database and its models, paths), ``catalog`` (ingest, browse pyramids, pairs),
``jobs`` (the queue, workers, job processes, submission), ``review`` (DEM tiles, profiles,
the 3D view), ``api`` (the FastAPI application and its routers) and ``cli`` (the ``ohrc``
command)."""
