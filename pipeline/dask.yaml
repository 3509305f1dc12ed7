# Dask settings of the clusters a job's tiles run on: read by
# pipeline.dask_settings.use_dask_settings before a local cluster starts, and by `dask
# scheduler` / `dask worker` through DASK_CONFIG (docker-compose.yml).
distributed:
  worker:
    # Sets the allocator (pipeline.allocator) and imports the stages' tile functions when a
    # worker starts, not in a job's first tasks.
    preload: [pipeline.worker_start]
