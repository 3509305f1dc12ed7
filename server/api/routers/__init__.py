"""REST routers, one module per resource, each with paths relative to ``/api`` (the
application includes them all in one ``/api`` router: ``server.api.app.api_router``)."""
