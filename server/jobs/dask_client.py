"""The Dask client the heavy stages map their tiles over (docs/architecture.md, Layers).

By default each worker starts a ``distributed.LocalCluster`` of its own: one single-threaded
worker process per CPU core, each with an equal share of the machine's memory; its
scheduler listens on loopback and so does its dashboard, which has no access control,
unless ``OHRC_DASK_DASHBOARD`` says otherwise. With
``OHRC_DASK_SCHEDULER=tcp://host:port`` it connects to that scheduler instead (a cluster
started with ``dask scheduler`` / ``dask worker``, or with dask-jobqueue on SLURM or PBS).
``OHRC_DASK_WORKERS=0`` disables Dask: stages then map their tiles serially. A local
cluster's workers start with the pipeline's Dask settings (``pipeline/dask.yaml``).

The job itself runs in a child process, which connects to the same scheduler by address
(``connect``); results do not depend on where a tile ran.
"""

from __future__ import annotations

import logging

from distributed import Client, LocalCluster, WorkerPlugin

from pipeline.dask_settings import use_dask_settings
from server.core.settings import JobSettings
from server.jobs.niceness import lower_priority

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 30


def get_client(settings: JobSettings) -> Client | None:
    """A client of the configured scheduler, or of a new local cluster; None without Dask."""
    if settings.dask_scheduler:
        log.info("connecting to the Dask scheduler at %s", settings.dask_scheduler)
        return connect(settings.dask_scheduler)
    workers = settings.local_dask_workers
    if workers == 0:
        return None
    use_dask_settings()
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        memory_limit="auto",
        host="127.0.0.1",
        dashboard_address=settings.dask_dashboard,
    )
    log.info(
        "started a local Dask cluster of %d workers, dashboard %s", workers, cluster.dashboard_link
    )
    client = Client(cluster, set_as_default=False)
    client.register_plugin(LowerPriority(settings.job_nice))
    return client


class LowerPriority(WorkerPlugin):
    """Runs a local cluster's workers (and those restarted later) at the jobs' niceness:
    they share the machine with the API."""

    name = "ohrc-lower-priority"

    def __init__(self, nice: int) -> None:
        self.nice = nice

    def setup(self, worker) -> None:  # noqa: ANN001 (distributed.Worker)
        lower_priority(self.nice)


def connect(address: str) -> Client:
    """A client of the scheduler at ``address``; raises OSError when it does not answer."""
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise OSError(
            f"no Dask scheduler answers at {address} ({exc}): start one, or unset "
            "OHRC_DASK_SCHEDULER to use a local cluster"
        ) from exc


def close_client(client: Client | None) -> None:
    """Close the client, and the local cluster it was given, if any."""
    if client is None:
        return
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


def scheduler_address(client: Client | None) -> str | None:
    """The scheduler's address, for the job processes to connect to."""
    return None if client is None else client.scheduler.address


def dashboard_link(client: Client | None) -> str | None:
    """The address of the Dask dashboard, shown in the job detail."""
    return None if client is None else client.dashboard_link
