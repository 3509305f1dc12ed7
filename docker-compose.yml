# OHRC DEM Studio on one or more hosts: the API, job workers, a Dask scheduler and Dask
# workers (scale them: `docker compose up --scale dask-worker=4 --scale worker=2`), one
# shared data volume (catalog files, job folders, the archive under /data/archive), and
# PostgreSQL as the database (the job queue is a table in it).
#   docker compose up --build      then open http://localhost:8000 (Dask's dashboard:
#   http://localhost:8787, published on the host's loopback only: it has no access control;
#   from another machine, use an SSH tunnel)
# Put the archive in the data volume (or mount a host folder at /data/archive) and ingest it:
#   docker compose exec api ohrc ingest /data/archive
# The API listens beyond loopback, so it needs an access token: put OHRC_API_TOKEN=<a long
# random secret> in the environment or in .env beside this file (browsers sign in at /login).

x-ohrc-environment: &ohrc-environment
  OHRC_API_TOKEN: ${OHRC_API_TOKEN:?set OHRC_API_TOKEN to a long random secret (see README)}
  OHRC_DATA_DIR: /data
  OHRC_ARCHIVE_ROOTS: /data/archive
  DATABASE_URL: postgresql+psycopg://ohrc:ohrc@postgres:5432/ohrc
  OHRC_DASK_SCHEDULER: tcp://dask-scheduler:8786
  DASK_CONFIG: /app/pipeline/dask.yaml  # the Dask workers' settings (pipeline.dask_settings)

x-ohrc-service: &ohrc-service
  build: .
  image: ohrc-dem-studio
  environment: *ohrc-environment
  volumes:
    - data:/data

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: ohrc
      POSTGRES_PASSWORD: ohrc
      POSTGRES_DB: ohrc
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "ohrc", "-d", "ohrc"]
      interval: 2s
      retries: 30

  api:  # migrates the database at start, so the workers wait until it answers
    <<: *ohrc-service
    command: ["ohrc", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 2s
      retries: 60
    depends_on:
      postgres:
        condition: service_healthy
      dask-scheduler:
        condition: service_started

  worker:  # SIGTERM returns its running jobs to the queue; another worker resumes them
    <<: *ohrc-service
    command: ["ohrc", "worker", "--data-dir", "/data", "--concurrency", "2"]
    stop_signal: SIGTERM
    stop_grace_period: 30s
    depends_on:
      api:
        condition: service_healthy

  dask-scheduler:
    <<: *ohrc-service
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786",
              "--dashboard-address", ":8787"]
    ports:
      - "127.0.0.1:8787:8787"  # loopback of the host only: the dashboard has no access control

  dask-worker:
    <<: *ohrc-service
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "1",
              "--nthreads", "1", "--memory-limit", "auto", "--local-directory", "/tmp/dask"]
    depends_on:
      - dask-scheduler

volumes:
  data:
  postgres:
