"""``/studies``: submit, list, read, cancel and delete studies, and query their results.

Submission validates the body against :class:`service.study_schema.StudyDefinition` (422 with
field-level messages), refuses a study over the case bound (413), stores it with its cases
(:func:`service.execution.create_study`) and dispatches it: to Celery when a broker is configured,
else to a local process pool in a background thread of this server.
"""

from __future__ import annotations

import json
import tomllib
from typing import Annotated, Any

from fastapi import APIRouter, File, HTTPException, Query, Response, UploadFile, status
from fastapi.encoders import jsonable_encoder
from pydantic import ValidationError

from service.api import schemas, views
from service.api.deps import CurrentOwner, SessionDep, SettingsDep, not_found
from service.study_schema import StudyDefinition

router = APIRouter(prefix="/studies", tags=["studies"])

ERRORS_404 = {404: {"description": "no such study for this token's owner"}}


def _owned(session: Any, owner: str, study_id: int) -> Any:
    from service.models import Study

    study = session.get(Study, study_id)
    if study is None or study.owner != owner:
        raise not_found("study", study_id)
    return study


def _submit(session: Any, owner: str, settings: Any, defn: StudyDefinition) -> Any:
    from service import execution, expansion

    try:
        study = execution.submit_study(session, owner, defn, broker_url=settings.broker_url)
    except expansion.StudyTooLarge as exc:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, detail=str(exc)) from None
    except execution.NotRunnable as exc:
        field, _, msg = str(exc).partition(": ")
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail=[
                {"loc": ["body", *field.split(".")], "msg": msg or str(exc), "type": "value_error"}
            ],
        ) from None
    if not settings.broker_url:
        db_url = settings.resolved_database_url
        execution.start_local_background(study.id, workers=settings.local_workers, db_url=db_url)
    return study


def _created(study: Any) -> schemas.StudyCreated:
    return schemas.StudyCreated(
        id=study.id,
        name=study.name,
        status=study.status,
        n_cases=study.n_cases,
        n_batches=study.n_batches,
        est_compute_s=study.est_compute_s,
        executor=study.executor,
    )


SUBMIT_RESPONSES: dict[int | str, dict[str, Any]] = {
    413: {"description": "the study expands into more cases than the bound"},
    422: {"description": "field-level validation messages"},
}


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=schemas.StudyCreated,
    responses=SUBMIT_RESPONSES,
)
def create_study(
    owner: CurrentOwner,
    session: SessionDep,
    settings: SettingsDep,
    definition: StudyDefinition,
    response: Response,
) -> schemas.StudyCreated:
    """Submit a study (the study-file schema as JSON); 201 with its id."""
    study = _submit(session, owner, settings, definition)
    response.headers["Location"] = f"/studies/{study.id}"
    return _created(study)


@router.post(
    "/upload",
    status_code=status.HTTP_201_CREATED,
    response_model=schemas.StudyCreated,
    responses=SUBMIT_RESPONSES,
)
async def upload_study(
    owner: CurrentOwner,
    session: SessionDep,
    settings: SettingsDep,
    response: Response,
    file: Annotated[UploadFile, File(description="a study file, .toml or .json")],
) -> schemas.StudyCreated:
    """Submit a study file (TOML or JSON, by its name or content) as a multipart upload."""
    from starlette.concurrency import run_in_threadpool

    limit = settings.max_upload_bytes  # type: ignore[attr-defined]
    data = await file.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(
            status.HTTP_413_CONTENT_TOO_LARGE, detail=f"file: larger than {limit} bytes"
        )
    try:
        text = data.decode("utf-8-sig")
        name = (file.filename or "").lower()
        is_json = name.endswith(".json") or (
            not name.endswith(".toml") and text.lstrip()[:1] == "{"
        )
        raw = json.loads(text) if is_json else tomllib.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail=[{"loc": ["body", "file"], "msg": f"not a study file: {exc}", "type": "parse"}],
        ) from None
    try:
        defn = StudyDefinition.model_validate(raw)
    except ValidationError as exc:
        errors = exc.errors(include_url=False, include_context=False, include_input=False)
        for e in errors:
            e["loc"] = ("body", "file", *e["loc"])
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, detail=jsonable_encoder(errors)
        ) from None
    study = await run_in_threadpool(_submit, session, owner, settings, defn)
    response.headers["Location"] = f"/studies/{study.id}"
    return _created(study)


@router.get("", response_model=schemas.StudyPage)
def list_studies(
    owner: CurrentOwner,
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 20,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    status_: Annotated[str | None, Query(alias="status", max_length=16)] = None,
) -> schemas.StudyPage:
    """The caller's studies, newest first, with their progress."""
    rows, total = views.owned_studies(session, owner, limit, offset, status_)
    counts = views.result_counts(session, [s.id for s in rows])
    return schemas.StudyPage(
        items=[views.summary(s, counts.get(s.id, {})) for s in rows],
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get("/{study_id}", response_model=schemas.StudyDetail, responses=ERRORS_404)
def get_study(owner: CurrentOwner, session: SessionDep, study_id: int) -> schemas.StudyDetail:
    """Status, counts by outcome, progress, timings and definition of a study."""
    study = _owned(session, owner, study_id)
    counts = views.result_counts(session, [study.id]).get(study.id, {})
    return views.detail(study, counts)


@router.post("/{study_id}/cancel", response_model=schemas.StudyDetail, responses=ERRORS_404)
def cancel_study(owner: CurrentOwner, session: SessionDep, study_id: int) -> schemas.StudyDetail:
    """Cancel a queued or running study: its pending batches will not run (idempotent)."""
    from service import execution

    _owned(session, owner, study_id)
    study = execution.cancel_study(session, owner, study_id)
    counts = views.result_counts(session, [study.id]).get(study.id, {})
    return views.detail(study, counts)


@router.delete("/{study_id}", status_code=status.HTTP_204_NO_CONTENT, responses=ERRORS_404)
def delete_study(owner: CurrentOwner, session: SessionDep, study_id: int) -> Response:
    """Delete a study with its cases and results (a running study is cancelled first)."""
    from service import execution

    study = _owned(session, owner, study_id)
    if study.status in ("queued", "running"):
        execution.cancel_study(session, owner, study_id)
    execution.delete_study(session, owner, study_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
