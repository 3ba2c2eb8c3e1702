"""FastAPI dependencies: settings, engine, a database session per request, the result cache and
its warmer, and the caller (owner).

``CurrentOwner`` resolves ``Authorization: Bearer <token>`` to the token's owner and answers 401
without a valid token. Routes look rows up *with* the owner, so another owner's ids answer 404
exactly like ids that do not exist (the store's NotFound, :mod:`service.api.errors`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from service.api.cache import ResultCache, Warmer
from service.api.settings import ApiSettings
from service.store import db
from service.store import tokens as auth
from service.study.schema import MAX_ID

bearer_scheme = HTTPBearer(
    auto_error=False,
    scheme_name="bearer",
    description="An API token from `railquake token create NAME`.",
)


def get_app_settings(request: Request) -> ApiSettings:
    """The application's settings (``create_app`` makes them an :class:`ApiSettings`)."""
    settings: ApiSettings = request.app.state.settings
    return settings


def get_engine(request: Request) -> Engine:
    """The application's SQLAlchemy engine."""
    engine: Engine = request.app.state.engine
    return engine


EngineDep = Annotated[Engine, Depends(get_engine)]


def get_session(request: Request) -> Iterator[Session]:
    """A session for one request: committed when the route returns, rolled back on an error.

    Routes that write commit themselves before answering (the exit code of a dependency may run
    after the response is sent, and a client may use what it was told at once).
    """
    with db.committing(request.app.state.sessionmaker()) as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session)]


def get_result_cache(request: Request) -> ResultCache:
    """The application's cache of result-query answers (:mod:`service.api.cache`)."""
    cache: ResultCache = request.app.state.result_cache
    return cache


def get_warmer(request: Request) -> Warmer | None:
    """The application's background warm-up of finished studies' grids (None: no warm-up)."""
    warmer: Warmer | None = getattr(request.app.state, "warmer", None)
    return warmer


CacheDep = Annotated[ResultCache, Depends(get_result_cache)]
WarmerDep = Annotated[Warmer | None, Depends(get_warmer)]
SettingsDep = Annotated[ApiSettings, Depends(get_app_settings)]


def unauthorized(detail: str) -> HTTPException:
    """A 401 with the ``WWW-Authenticate: Bearer`` challenge."""
    return HTTPException(
        status_code=status.HTTP_401_UNAUTHORIZED,
        detail=detail,
        headers={"WWW-Authenticate": "Bearer"},
    )


def current_owner(
    session: SessionDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
) -> str:
    """The owner of the presented bearer token; 401 when it is missing or unknown."""
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    token = credentials.credentials.strip()
    if not token or len(token) > 512:
        raise unauthorized("invalid bearer token")
    owner = auth.owner_for_token(session, token)
    if owner is None:
        raise unauthorized("invalid bearer token")
    if session.dirty:
        session.commit()  # last_used_at: committed now, not when the request's session closes
    return owner


CurrentOwner = Annotated[str, Depends(current_owner)]


#: path ids are bounded like every id of a study definition (database ids are 32-bit)
StudyId = Annotated[int, Path(ge=1, le=MAX_ID, description="a study id")]
CaseId = Annotated[int, Path(ge=1, le=MAX_ID, description="a case id of the study")]
MotionId = Annotated[int, Path(ge=1, le=MAX_ID, description="a stored motion id")]
