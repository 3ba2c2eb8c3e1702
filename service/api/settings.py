"""The HTTP API's settings (the service settings plus the API's own bounds, ``RAILQUAKE_`` env)
and the version it reports (the OpenAPI document, ``GET /health``)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _pkg_version

from pydantic import Field

from service.settings import Settings

__all__ = ["ApiSettings", "railquake_version"]


def railquake_version() -> str:
    """The installed railquake version ("0+unknown" when not installed)."""
    try:
        return _pkg_version("railquake")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "0+unknown"


class ApiSettings(Settings):
    """The service settings plus the HTTP API's own bounds (same ``RAILQUAKE_`` env prefix)."""

    #: largest accepted upload (motion file or study file), bytes
    max_upload_bytes: int = Field(default=20 * 1024 * 1024, ge=1024)
    #: most points a recomputed time history returns (decimated beyond)
    history_max_points: int = Field(default=5000, ge=10, le=100_000)
