"""``/studies``: submit, list, read, cancel and delete studies, and query their results.

Submission validates the body against :class:`service.study_schema.StudyDefinition` (422 with
field-level messages), refuses a study over the case bound (413), stores it with its cases
(:func:`service.execution.create_study`) and dispatches it: to Celery when a broker is configured,
else to a local process pool in a background thread of this server.
"""

from __future__ import annotations

import io
import json
import tomllib
from typing import Annotated, Any, Literal

from fastapi import APIRouter, File, HTTPException, Query, Request, Response, UploadFile, status
from fastapi.encoders import jsonable_encoder
from fastapi.responses import StreamingResponse
from pydantic import ValidationError

from service import queries
from service.api import schemas, views
from service.api.cache import ResultCache
from service.api.deps import (
    CacheDep,
    CaseId,
    CurrentOwner,
    SessionDep,
    SettingsDep,
    StudyId,
)
from service.study_schema import StudyDefinition

router = APIRouter(prefix="/studies", tags=["studies"])

ERRORS_404: dict[int | str, dict[str, Any]] = {
    404: {"description": "no such study for this token's owner"}
}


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
    request: Request,
    limit: Annotated[int, Query(ge=1, le=500)] = 20,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> schemas.StudyPage:
    """The caller's studies, newest first, with their progress."""
    infos, total = queries.list_studies(session, owner, offset=offset, limit=limit)
    _warm_finished(request, owner, infos)
    return schemas.StudyPage(
        items=[views.study_summary(i) for i in infos], total=total, limit=limit, offset=offset
    )


@router.get("/{study_id}", response_model=schemas.StudyDetail, responses=ERRORS_404)
def get_study(
    owner: CurrentOwner, session: SessionDep, request: Request, study_id: StudyId
) -> schemas.StudyDetail:
    """Status, counts by outcome, progress, timings and definition of a study."""
    info = queries.study_status(session, owner, study_id, with_definition=True)
    _warm_finished(request, owner, [info])
    return views.study_detail(info)


@router.post("/{study_id}/cancel", response_model=schemas.StudyDetail, responses=ERRORS_404)
def cancel_study(
    owner: CurrentOwner, session: SessionDep, study_id: StudyId
) -> schemas.StudyDetail:
    """Cancel a queued or running study: its pending batches will not run (idempotent)."""
    from service import execution

    execution.cancel_study(session, owner, study_id)
    return views.study_detail(queries.study_status(session, owner, study_id, with_definition=True))


@router.post(
    "/{study_id}/resume",
    response_model=schemas.StudyDetail,
    responses={
        **ERRORS_404,
        409: {"description": "the study is queued or running (cancel it first)"},
        503: {"description": "the broker does not answer"},
    },
)
def resume_study(
    owner: CurrentOwner, session: SessionDep, settings: SettingsDep, study_id: StudyId
) -> schemas.StudyDetail:
    """Compute the missing cases of a cancelled or failed study; the results stored are kept
    (a done study is answered as it is; a queued or running one is 409)."""
    from service import execution

    try:
        execution.resume_study(
            session,
            owner,
            study_id,
            broker_url=settings.broker_url,
            db_url=settings.resolved_database_url,
        )
    except execution.StudyBusy as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    except RuntimeError as exc:  # an unreachable broker
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=str(exc)) from None
    return views.study_detail(queries.study_status(session, owner, study_id, with_definition=True))


@router.delete("/{study_id}", status_code=status.HTTP_204_NO_CONTENT, responses=ERRORS_404)
def delete_study(owner: CurrentOwner, session: SessionDep, study_id: StudyId) -> Response:
    """Delete a study with its cases and results (a queued or running study is cancelled
    first; batches already running finish and their results are dropped)."""
    from service import execution

    execution.cancel_study(session, owner, study_id)
    execution.delete_study(session, owner, study_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# ----------------------------------------------------------------------------- results

Model = Literal["simplified", "detailed"]
CaseStatus = Literal["pending", "ok", "wheel_unloaded", "derailed", "diverged"]


def correlation_answer(
    session: Any, cache: ResultCache, owner: str, study_id: int, amplitude: float | None
) -> schemas.CorrelationAnswer:
    """The correlation answer, from the cache or :func:`service.queries.correlation_grid`."""

    def compute() -> schemas.CorrelationAnswer:
        grids = queries.correlation_grid(session, owner, study_id, amplitude)
        return schemas.CorrelationAnswer(grids=[g.to_dict() for g in grids])  # type: ignore[misc]

    return cache.study_answer(session, owner, study_id, "correlation", amplitude, compute)


def ratio_answer(
    session: Any, cache: ResultCache, owner: str, study_id: int, motion: str | None
) -> schemas.RatioAnswer:
    """The ratio answer, from the cache or :func:`service.queries.ratio_grid`."""

    def compute() -> schemas.RatioAnswer:
        grids = queries.ratio_grid(session, owner, study_id, motion)
        return schemas.RatioAnswer(grids=[g.to_dict() for g in grids])  # type: ignore[misc]

    return cache.study_answer(session, owner, study_id, "ratios", motion, compute)


def warm_job(factory: Any, cache: ResultCache) -> Any:
    """The :class:`~service.api.cache.Warmer` job: a finished study's grids into the cache."""

    def job(owner: str, study_id: int) -> None:
        with factory() as session:
            correlation_answer(session, cache, owner, study_id, None)
            ratio_answer(session, cache, owner, study_id, None)

    return job


def _warm_finished(request: Request, owner: str, infos: Any) -> None:
    warmer = getattr(request.app.state, "warmer", None)
    if warmer is None:
        return
    for info in infos:
        if info.status == "done" and info.n_results == info.n_cases:
            warmer.warm(owner, info.id)


def _positive(description: str) -> Any:
    """A finite positive float query parameter (NaN and infinity refused with 422)."""
    return Query(gt=0, le=1e6, allow_inf_nan=False, description=description)


@router.get("/{study_id}/spectra", response_model=schemas.SpectraAnswer, responses=ERRORS_404)
def get_spectra(
    owner: CurrentOwner,
    session: SessionDep,
    study_id: StudyId,
    model: Model | None = None,
    T_eq: Annotated[float | None, _positive("s")] = None,
    w_s: Annotated[float | None, _positive("kN/m")] = None,
    amplitude: Annotated[float | None, _positive("gal")] = None,
) -> schemas.SpectraAnswer:
    """Displacement response spectra (peak mm over the sine periods), filtered by model, T_eq
    (s), w_s (kN/m) and amplitude (gal) (the paper's Fig. 6a)."""

    series = queries.spectra(session, owner, study_id, model, T_eq, w_s, amplitude)
    return schemas.SpectraAnswer(series=[s.to_dict() for s in series])  # type: ignore[misc]


@router.get(
    "/{study_id}/correlation", response_model=schemas.CorrelationAnswer, responses=ERRORS_404
)
def get_correlation(
    owner: CurrentOwner,
    session: SessionDep,
    cache: CacheDep,
    study_id: StudyId,
    amplitude: Annotated[float | None, _positive("gal")] = None,
) -> schemas.CorrelationAnswer:
    """Correlation of the detailed and simplified spectra on the T_eq × w_s grid, one grid per
    sine amplitude or only ``amplitude`` (gal) (the paper's Fig. 6b). Empty without both models."""

    return correlation_answer(session, cache, owner, study_id, amplitude)


@router.get("/{study_id}/ratios", response_model=schemas.RatioAnswer, responses=ERRORS_404)
def get_ratios(
    owner: CurrentOwner,
    session: SessionDep,
    cache: CacheDep,
    study_id: StudyId,
    motion: Annotated[
        str | None,
        Query(max_length=100, description="a wave key (design:L1/G3, record:5) or L1/G3"),
    ] = None,
) -> schemas.RatioAnswer:
    """Displacement ratio simplified / detailed on the T_eq × w_s grid, one grid per design
    motion or record, or only ``motion`` (the paper's Fig. 8)."""

    return ratio_answer(session, cache, owner, study_id, motion)


@router.get("/{study_id}/cases", response_model=schemas.CasePage, responses=ERRORS_404)
def list_cases(
    owner: CurrentOwner,
    session: SessionDep,
    study_id: StudyId,
    model: Model | None = None,
    T_eq: Annotated[float | None, _positive("s")] = None,
    w_s: Annotated[float | None, _positive("kN/m")] = None,
    wave: Annotated[str | None, Query(max_length=100)] = None,
    amplitude: Annotated[float | None, _positive("gal")] = None,
    period: Annotated[float | None, _positive("s")] = None,
    status_: Annotated[CaseStatus | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> schemas.CasePage:
    """A page of the study's cases in expansion order, filtered by coordinates and status."""
    infos, total = queries.list_cases(
        session,
        owner,
        study_id,
        model=model,
        T_eq=T_eq,
        w_s=w_s,
        wave=wave,
        amplitude=amplitude,
        period=period,
        status=status_,
        offset=offset,
        limit=limit,
    )
    return schemas.CasePage(
        items=[views.case_out(i) for i in infos], total=total, limit=limit, offset=offset
    )


@router.get("/{study_id}/cases/{case_id}", response_model=schemas.CaseDetail, responses=ERRORS_404)
def get_case(
    owner: CurrentOwner, session: SessionDep, study_id: StudyId, case_id: CaseId
) -> schemas.CaseDetail:
    """One case: coordinates, peaks (mm, gal, kN), outcome and the stored result summary."""
    info = queries.get_case(session, owner, study_id, case_id)
    return views.case_out(info, with_summary=True)  # type: ignore[return-value]


@router.get(
    "/{study_id}/cases/{case_id}/history",
    response_model=schemas.HistoryAnswer,
    responses={**ERRORS_404, 503: {"description": "the case's model is not available"}},
)
def get_case_history(
    owner: CurrentOwner,
    session: SessionDep,
    settings: SettingsDep,
    study_id: StudyId,
    case_id: CaseId,
    max_points: Annotated[int | None, Query(ge=10, le=100_000)] = None,
) -> schemas.HistoryAnswer:
    """Time histories of one case, recomputed on demand from its definition (record=True) and
    decimated to at most ``max_points`` (default 5,000) points (the paper's Fig. 7)."""
    from service import execution

    info = queries.get_case(session, owner, study_id, case_id)
    bound = settings.history_max_points  # type: ignore[attr-defined]
    try:
        result = execution.recompute_case(session, owner, study_id, case_id, record=True)
    except RuntimeError as exc:  # a model missing from this installation
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=str(exc)) from None
    return views.history_answer(info, result, min(max_points or bound, bound))


@router.get(
    "/{study_id}/export.csv",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/csv": {}}}, **ERRORS_404},
)
def export_csv(owner: CurrentOwner, session: SessionDep, study_id: StudyId) -> StreamingResponse:
    """Every case of the study as CSV: coordinates, outcome and peaks (mm, kN)."""
    buf = io.StringIO()
    queries.write_cases_csv(session, owner, study_id, buf)
    return StreamingResponse(
        iter([buf.getvalue()]),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="study-{study_id}.csv"'},
    )
