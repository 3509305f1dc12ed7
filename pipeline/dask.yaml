# Dask settings of the clusters a job's tiles run on: read by
# pipeline.dask_settings.use_dask_settings before a local cluster starts, and by `dask
# scheduler` / `dask worker` through DASK_CONFIG (docker-compose.yml).
distributed:
  worker:
    # Imports the stages' tile functions when a worker starts, not in a job's first tasks.
    preload: [pipeline.worker_start]
  nanny:
    pre-spawn-environ:
      # Dask sets 65536 by default. Any value also fixes glibc's mmap threshold at 128 kB,
      # so that every numpy temporary above it is mapped afresh and faulted in page by page:
      # the grid stage's four COGs took 6.2 s on two workers with it, 3.2-3.7 s without.
      MALLOC_TRIM_THRESHOLD_: null
