"""Database engine, sessions and migrations (SQLite by default, PostgreSQL through the same URL).

- :func:`get_engine` returns one engine per URL (the settings' URL by default). On first use in a
  process it brings the schema up to date with Alembic when ``settings.auto_upgrade`` is true
  (the default), so that a laptop needs no setup step; ``railquake db upgrade`` does it by hand.
- :func:`session_scope` is a context manager: a Session committed on success, rolled back on error.
- SQLite runs in WAL mode with a 30 s busy timeout and foreign keys on, so that the local
  executor's worker processes can write to one file.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from service.settings import get_settings

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"

_engines: dict[str, Engine] = {}
#: URLs whose schema this process (or the parent it was forked from) found up to date
_verified: set[str] = set()
_factories: dict[str, sessionmaker[Session]] = {}
_lock = threading.Lock()


def database_url(url: str | None = None) -> str:
    """``url`` or the configured database URL (:attr:`Settings.resolved_database_url`)."""
    return url or get_settings().resolved_database_url


def _sqlite_pragmas(dbapi_conn, _record) -> None:  # type: ignore[no-untyped-def]
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()


def _make_engine(url: str) -> Engine:
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        if u.database and u.database != ":memory:":
            Path(u.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"timeout": 30})
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    try:
        return create_engine(url, pool_pre_ping=True)
    except ModuleNotFoundError as exc:  # its driver (psycopg: the postgres extra) is imported here
        raise RuntimeError(
            f"{u.drivername}: the database driver {exc.name} is missing; for PostgreSQL: "
            "pip install 'railquake[postgres]'"
        ) from None


def get_engine(url: str | None = None, upgrade_schema: bool | None = None) -> Engine:
    """The engine of ``url`` (default: the settings' URL), created once per process.

    On creation the schema is upgraded to the newest migration if ``upgrade_schema`` (default:
    ``settings.auto_upgrade``) is true.
    """
    url = database_url(url)
    with _lock:
        engine = _engines.get(url)
        if engine is None:
            engine = _make_engine(url)
            _engines[url] = engine
            _factories[url] = sessionmaker(engine, expire_on_commit=False)
            do_upgrade = get_settings().auto_upgrade if upgrade_schema is None else upgrade_schema
            if do_upgrade and url not in _verified:
                try:
                    if current_revision(engine) != head_revision():
                        upgrade(url, engine=engine)
                    _verified.add(url)
                except Exception:
                    del _engines[url]
                    del _factories[url]
                    engine.dispose()
                    raise
    return engine


def session_factory(url: str | None = None) -> sessionmaker[Session]:
    """The sessionmaker bound to :func:`get_engine` of ``url``."""
    get_engine(url)
    return _factories[database_url(url)]


@contextmanager
def committing(session: Session) -> Iterator[Session]:
    """``session`` for one block: committed when the block succeeds, rolled back when it raises,
    closed in either case."""
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


@contextmanager
def session_scope(url: str | None = None) -> Iterator[Session]:
    """A Session on ``url``: committed when the block succeeds, rolled back when it raises."""
    with committing(session_factory(url)()) as session:
        yield session


def after_fork() -> None:
    """In a forked child: a fresh connection pool for every engine (the parent's connections are
    left alone), keeping the engines themselves, with their compiled-statement caches and the
    schema check already done, so that the child does not compile its statements again."""
    for engine in list(_engines.values()):
        engine.dispose(close=False)


def dispose_engines(close: bool = True) -> None:
    """Forget every engine of this process (``close=False`` in a forked child: leave the parent's
    connections alone; the schema check already done is kept). ``close=True`` also forgets which
    schemas were found up to date."""
    with _lock:
        for engine in _engines.values():
            engine.dispose(close=close)
        _engines.clear()
        _factories.clear()
        if close:
            _verified.clear()


def _alembic_config(url: str):  # type: ignore[no-untyped-def]
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["url"] = url
    return cfg


def head_revision() -> str | None:
    """The newest migration's revision id."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_alembic_config("")).get_current_head()


def current_revision(engine: Engine) -> str | None:
    """The revision the database of ``engine`` is at (None: no schema yet)."""
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(url: str | None = None, revision: str = "head", engine: Engine | None = None) -> str:
    """Apply the migrations up to ``revision`` to the database at ``url``; return the revision."""
    return _migrate("upgrade", url, revision, engine)


def downgrade(url: str | None, revision: str, engine: Engine | None = None) -> str:
    """Undo the migrations after ``revision`` on the database at ``url``; return the revision."""
    return _migrate("downgrade", url, revision, engine)


def dialect_insert(session: Session, table: Any) -> Any:
    """An ``INSERT`` of ``table`` (a Table or a mapped class) in the dialect of ``session``'s
    database, with its ``on_conflict_do_nothing`` / ``on_conflict_do_update``: railquake
    stores in SQLite and PostgreSQL, whose upserts are spelled alike."""
    from sqlalchemy.dialects import postgresql, sqlite

    name = session.get_bind().dialect.name
    if name == "postgresql":
        return postgresql.insert(table)
    if name == "sqlite":
        return sqlite.insert(table)
    raise RuntimeError(f"database: {name} is not supported (SQLite or PostgreSQL)")


def _migrate(direction: str, url: str | None, revision: str, engine: Engine | None) -> str:
    """Run Alembic's ``upgrade`` or ``downgrade`` to ``revision`` in one transaction.

    On SQLite, foreign keys are not enforced while the migrations run: a migration that alters a
    table recreates it (Alembic's batch mode: copy, drop the old one, rename), and dropping a
    table with enforcement on would cascade into the rows that reference it (every result of a
    recreated ``cases`` table). ``PRAGMA foreign_key_check`` then checks that every reference
    still holds before the migration commits.
    """
    from alembic import command

    url = database_url(url)
    own = engine is None
    if engine is None:
        engine = _make_engine(url)
    sqlite = engine.dialect.name == "sqlite"
    try:
        cfg = _alembic_config(url)
        with engine.connect() as conn:
            raw: Any = conn.connection.driver_connection
            if sqlite:
                conn.exec_driver_sql("PRAGMA foreign_keys=OFF")  # outside a transaction
                conn.commit()
                # the driver opens transactions only before data statements, so DDL would
                # commit on its own: transactions are begun explicitly for the migration, which
                # then commits or rolls back as a whole (SQLAlchemy's pysqlite recipe)
                isolation, raw.isolation_level = raw.isolation_level, None
            try:
                with conn.begin():
                    if sqlite:
                        conn.exec_driver_sql("BEGIN IMMEDIATE")  # a concurrent upgrade waits
                    cfg.attributes["connection"] = conn
                    getattr(command, direction)(cfg, revision)
                    if sqlite:
                        bad = conn.exec_driver_sql("PRAGMA foreign_key_check").all()
                        if bad:
                            raise RuntimeError(f"migration broke {len(bad)} references: {bad[:3]}")
            finally:
                if sqlite:
                    raw.isolation_level = isolation
                    conn.exec_driver_sql("PRAGMA foreign_keys=ON")
                    conn.commit()
        return current_revision(engine) or ""
    finally:
        if own:
            engine.dispose()
