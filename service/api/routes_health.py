"""``GET /health``: is the database reachable, and the broker (when one is configured)?"""

from __future__ import annotations

import time
from collections.abc import Callable

from fastapi import APIRouter, Response
from pydantic import BaseModel
from sqlalchemy import Engine, text

from service.api.deps import EngineDep, SettingsDep
from service.api.settings import railquake_version

router = APIRouter(tags=["health"])


class Check(BaseModel):
    """One dependency's state: ``ok`` or not, the time the probe took (ms) and the error if any."""

    ok: bool
    latency_ms: float
    detail: str | None = None


class Health(BaseModel):
    """Health of the service: ``status`` is ``ok`` when every configured dependency answers."""

    status: str
    version: str
    database: Check
    broker: Check | None
    executor: str


def _probe(fn: Callable[[], None]) -> Check:
    """Call ``fn``; its latency (ms) and, when it raised, the error."""
    t0 = time.perf_counter()
    try:
        fn()
        return Check(ok=True, latency_ms=1e3 * (time.perf_counter() - t0))
    except Exception as exc:  # noqa: BLE001 - any failure means "not reachable"
        return Check(
            ok=False,
            latency_ms=1e3 * (time.perf_counter() - t0),
            detail=f"{type(exc).__name__}: {exc}"[:300],
        )


def _ping_database(engine: Engine) -> None:
    """``SELECT 1`` on a connection of ``engine``."""
    with engine.connect() as conn:
        conn.execute(text("SELECT 1"))


def _ping_broker(url: str) -> None:
    """Redis ``PING`` (2 s timeouts); for another Celery transport (amqp, ...) a connection
    opened and closed."""
    if url.startswith(("redis://", "rediss://", "unix://")):
        import redis

        client = redis.Redis.from_url(url, socket_timeout=2.0, socket_connect_timeout=2.0)
        try:
            client.ping()
        finally:
            client.close()
    else:
        from kombu import Connection

        with Connection(url, connect_timeout=2.0) as conn:
            conn.ensure_connection(max_retries=1)


@router.get(
    "/health",
    response_model=Health,
    responses={503: {"model": Health, "description": "a dependency does not answer"}},
)
def health(response: Response, engine: EngineDep, settings: SettingsDep) -> Health:
    """Database (``SELECT 1``) and broker (Redis ``PING``) reachability; 503 when one fails.

    No token needed. ``broker`` is null when no broker is configured (the local executor).
    """
    url = settings.broker_url
    database = _probe(lambda: _ping_database(engine))
    broker = _probe(lambda: _ping_broker(url)) if url else None
    ok = database.ok and (broker is None or broker.ok)
    if not ok:
        response.status_code = 503
    return Health(
        status="ok" if ok else "unavailable",
        version=railquake_version(),
        database=database,
        broker=broker,
        executor="celery" if url else "local",
    )
