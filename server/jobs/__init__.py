"""The job queue (DESIGN section 7): a table in the application database, workers that
claim jobs atomically and run the pipeline in a child process per job, the Dask client the
heavy stages map their tiles over, and the job folders under ``<data dir>/jobs/``.

Modules: ``config`` (settings), ``queue`` (state transitions in SQL), ``wakeup`` (NOTIFY
and LISTEN), ``runner`` (the pipeline a job runs, and its process), ``supervisor`` (one
running job), ``worker`` (claims, heartbeat, shutdown), ``dask_client``, ``submit``
(validating a request into a spec), ``files`` (job folders, artifacts), ``detail``,
``events`` (server-sent progress), ``schemas``, ``cli`` (``ohrc worker``).
"""
