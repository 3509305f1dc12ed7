"""Alembic environment without an ini file: ``server.core.db.alembic_config`` supplies the URL.

Run migrations with ``server.core.db.upgrade_to_head(url)`` (the application does it at start).
"""
from alembic import context

from server.core.db import make_engine
from server.core.models import Base

url = context.config.get_main_option("sqlalchemy.url")

if context.is_offline_mode():
    context.configure(url=url, target_metadata=Base.metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()
else:
    engine = make_engine(url)
    with engine.connect() as connection:
        context.configure(
            connection=connection, target_metadata=Base.metadata, render_as_batch=True
        )
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()
