"""What every part of the server stands on: settings read from the environment
(``settings``, with the access settings of ``access``), the catalog database (``db``:
engine, sessions, migrations; ``models``: its tables) and user-supplied paths resolved inside
the folders the server may read (``paths``). See docs/architecture.md, Layers."""
