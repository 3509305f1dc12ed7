"""Waking idle workers as soon as a job is queued.

On PostgreSQL, queueing a job sends ``NOTIFY ohrc_jobs`` (delivered when its transaction
commits) and every worker LISTENs on a connection of its own, so a worker on any host
claims the job within milliseconds. On SQLite a separate ``ohrc worker`` polls every
``OHRC_WORKER_POLL_S``; the worker embedded in ``ohrc serve`` is woken by the API itself.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from sqlalchemy import make_url, text
from sqlalchemy.orm import Session

log = logging.getLogger(__name__)

CHANNEL = "ohrc_jobs"
CHANGES_CHANNEL = "ohrc_job_changes"
"""Notified at every change of a job's row (``notify_change``): the API's event streams
listen (``server.jobs.broadcast``)."""
LISTEN_TIMEOUT_S = 1.0
RECONNECT_S = 5.0


def notify(session: Session) -> None:
    """Tell listening workers that a job was queued (PostgreSQL only; at commit)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text(f"NOTIFY {CHANNEL}"))


def notify_change(session: Session) -> None:
    """Tell the listening event streams that a job changed (PostgreSQL only; at commit)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text(f"NOTIFY {CHANGES_CHANNEL}"))


def listen(
    database_url: str, wake: Callable[[], None], stop: threading.Event, channel: str = CHANNEL
) -> None:
    """Call ``wake`` at each notification on ``channel`` until ``stop`` is set (PostgreSQL
    only; returns at once elsewhere); after a lost connection, reconnect every
    RECONNECT_S."""
    url = make_url(database_url)
    if url.get_backend_name() != "postgresql":
        return
    import psycopg

    conninfo = url.set(drivername="postgresql").render_as_string(hide_password=False)
    while not stop.is_set():
        try:
            with psycopg.connect(conninfo, autocommit=True) as connection:
                connection.execute(f"LISTEN {channel}")
                wake()  # jobs queued while no one listened
                while not stop.is_set():
                    for _ in connection.notifies(timeout=LISTEN_TIMEOUT_S, stop_after=1):
                        wake()
        except psycopg.Error as exc:
            log.warning("cannot listen for queued jobs (%s): polling until reconnected", exc)
            stop.wait(RECONNECT_S)
