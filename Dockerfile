# OHRC DEM Studio: one image for every service of docker-compose.yml (the API, the job
# workers, the Dask scheduler and the Dask workers, which run the pipeline's tile functions).
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    OHRC_DATA_DIR=/data

WORKDIR /app
COPY pyproject.toml README.md ./
COPY pipeline ./pipeline
COPY server ./server
COPY alembic ./alembic
COPY web ./web
# Editable: the application reads its migrations and web files beside its packages.
RUN pip install -e . && mkdir -p /data

VOLUME /data
EXPOSE 8000 8786 8787
CMD ["ohrc", "serve", "--host", "0.0.0.0", "--port", "8000"]
