"""Alembic environment of railquake: the URL comes from the settings (RAILQUAKE_DATABASE_URL).

``service.store.db.upgrade`` passes an open connection in ``config.attributes["connection"]``; the
command-line ``alembic -c migrations/alembic.ini upgrade head`` builds one from the settings.
On PostgreSQL the migration takes a transaction-level advisory lock first, so that several
processes upgrading at once (workers starting together) run it one after the other.
"""

from __future__ import annotations

from logging.config import fileConfig

from alembic import context
from sqlalchemy import create_engine, text

from service.store.models import Base

config = context.config
if config.config_file_name is not None and not config.attributes.get("connection"):
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = Base.metadata
ADVISORY_LOCK_ID = 7_146_337_501


def _url() -> str:
    url = config.attributes.get("url")
    if url:
        return url
    from service.settings import get_settings

    return get_settings().resolved_database_url


def _run(connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
    )
    with context.begin_transaction():
        if connection.dialect.name == "postgresql":
            connection.execute(text(f"SELECT pg_advisory_xact_lock({ADVISORY_LOCK_ID})"))
        context.run_migrations()


def run_migrations_offline() -> None:
    """Emit SQL to stdout (``alembic upgrade head --sql``)."""
    context.configure(url=_url(), target_metadata=target_metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    """Run the migrations on a live connection."""
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = create_engine(_url())
    with engine.connect() as conn:
        _run(conn)
        conn.commit()
    engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
