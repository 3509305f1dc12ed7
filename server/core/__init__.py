"""What every part of the server stands on: settings read from the environment
(``settings``, with the access settings of ``access``), the catalog database (``db``:
engine, sessions, migrations; ``models``: its tables), user-supplied paths resolved inside
the folders the server may read (``paths``), the rule for every file opened
(``file_access``), the rasters each request thread keeps open (``datasets``) and what the
API serves at once (``admission``, ``limits``). See docs/architecture.md, Layers."""
