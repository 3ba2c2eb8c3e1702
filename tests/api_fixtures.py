"""pytest fixtures for the HTTP API tests: a real API server and a real Celery worker.

- ``api_stack`` (session): on the PostgreSQL database of ``pg_url`` and the Redis of ``redis_url``
  (tests/services.py), starts a Celery worker process on a queue of its own and the API server
  (``uvicorn --factory service.api.app:create_app``) on a free 127.0.0.1 port, both configured
  through RAILQUAKE_* variables only; stops both at the end. ``api_stack.token(owner)`` stores a
  new token and returns it.
- ``chromium_path``: Debian's ``/usr/bin/chromium`` (or ``RAILQUAKE_CHROMIUM``); skipped when
  missing, except under ``CI=true``, where it fails (``make setup`` installs it).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def in_ci() -> bool:
    """True under ``CI=true`` (missing services fail instead of skipping)."""
    return os.environ.get("CI", "").lower() == "true"


def unavailable(message: str) -> None:
    """Skip with ``message``, or fail under CI."""
    if in_ci():
        pytest.fail(message + "; CI=true requires it", pytrace=False)
    pytest.skip(message)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(5)


def start_server(
    env: dict[str, str], log: Path, timeout: float = 60.0
) -> tuple[subprocess.Popen, str]:
    """Start the API under uvicorn with ``env``; wait for ``/health``; return (process, URL)."""
    import httpx

    port = free_port()
    cmd = [
        sys.executable, "-m", "uvicorn", "--factory", "service.api.app:create_app",
        "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning",
    ]  # fmt: skip
    fh = log.open("wb")
    proc = subprocess.Popen(
        cmd, env=env, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"API server exited ({proc.returncode}): {log.read_text()[-2000:]}")
        try:
            if httpx.get(base + "/health", timeout=2.0).status_code in (200, 503):
                return proc, base
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    _stop(proc)
    raise RuntimeError(f"API server did not answer in {timeout} s: {log.read_text()[-2000:]}")


def start_worker(env: dict[str, str], queue: str, log: Path) -> subprocess.Popen:
    """Start a Celery worker (one process) consuming ``queue``."""
    cmd = [
        sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker",
        "-Q", queue, "--concurrency", "1", "--loglevel", "WARNING", "--without-heartbeat",
        "--without-gossip", "--without-mingle",
    ]  # fmt: skip
    fh = log.open("wb")
    return subprocess.Popen(
        cmd, env=env, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True
    )


@dataclass
class ApiStack:
    """A running API server (``base_url``) and Celery worker on one database (``db_url``)."""

    base_url: str
    db_url: str
    env: dict[str, str]
    logs: Path
    owners: list[str] = field(default_factory=list)

    def token(self, owner: str, name: str = "test") -> str:
        """Store a new API token of ``owner``; return it."""
        from service.store import db
        from service.store.tokens import create_token

        with db.session_scope(self.db_url) as s:
            return create_token(s, name, owner)

    def headers(self, owner: str) -> dict[str, str]:
        """Authorization headers of a new token of ``owner``."""
        return {"Authorization": f"Bearer {self.token(owner)}"}


def stack_env(db_url: str, broker_url: str, queue: str, data_dir: Path) -> dict[str, str]:
    """The environment of the API server and worker processes."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAILQUAKE_")}
    env.update(
        RAILQUAKE_DATABASE_URL=db_url,
        RAILQUAKE_BROKER_URL=broker_url,
        RAILQUAKE_CELERY_QUEUE=queue,
        RAILQUAKE_AUTO_UPGRADE="false",
        RAILQUAKE_DATA_DIR=str(data_dir),
        RAILQUAKE_MAX_CASES_PER_STUDY="5000",
        RAILQUAKE_MAX_UPLOAD_BYTES="262144",
        PYTHONPATH=str(REPO),
    )
    return env


@pytest.fixture(scope="session")
def api_stack(
    pg_url: str, redis_url: str, celery_queue: str, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ApiStack]:
    """The API server and a Celery worker on PostgreSQL and Redis (see the module docstring)."""
    logs = tmp_path_factory.mktemp("api-stack")
    queue = f"{celery_queue}-api"
    env = stack_env(pg_url, redis_url, queue, logs / "data")
    worker = start_worker(env, queue, logs / "worker.log")
    try:
        server, base = start_server(env, logs / "server.log")
    except BaseException:
        _stop(worker)
        raise
    try:
        yield ApiStack(base, pg_url, env, logs)
    finally:
        _stop(server)
        _stop(worker)


@pytest.fixture(scope="session")
def chromium_path() -> str:
    """Path of a Chromium binary for the headless browser test."""
    path = os.environ.get("RAILQUAKE_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(path).is_file():
        unavailable(f"Chromium not found at {path} (apt-get install chromium; make setup does it)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError as exc:
        unavailable(f"playwright is not installed ({exc}); pip install -e '.[dev]'")
    return path
