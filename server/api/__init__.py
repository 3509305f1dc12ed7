"""The HTTP API: the FastAPI application (``app``: every router under one ``/api`` router,
the web files at ``/``), the routers (``routers``, one module per resource), the
dependencies they share (``deps``), the request and answer schemas (``schemas``), access
control (``auth``), error answers (``errors``) and conditional GET (``http_cache``). See
docs/architecture.md, Layers."""
