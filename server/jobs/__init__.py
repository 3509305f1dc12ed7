"""The job queue (docs/architecture.md, Layers): a table in the application database,
workers that claim jobs atomically and run the pipeline in a child process per job, the
Dask client the heavy stages map their tiles over, and the job folders under
``<data dir>/jobs/`` (docs/architecture.md, Data on disk).

Modules: ``queue`` (state transitions in SQL), ``wakeup`` (NOTIFY and LISTEN),
``pipelines`` (the pipeline a job runs), ``runner`` (the process it runs in), ``niceness``,
``supervisor`` (one running job), ``worker`` (claims, heartbeat, shutdown),
``dask_client``, ``submit`` (validating a request into a spec), ``estimate`` (time and size
before queueing), ``files`` (job folders, artifacts), ``detail``, ``events`` (server-sent
progress), ``schemas``. Their settings are ``server.core.settings.JobSettings``; the
``ohrc worker`` command is ``server.cli.worker``.
"""
