"""Submitting and resuming studies the way the API server runs them: worker.dispatch's policy
(the CLI's too), then, without a broker, the study's batches in a local process pool in a
background thread of this server. Domain errors (StudyTooLarge, NotRunnable, StudyBusy,
NotFound, BrokerUnavailable) pass through to the app's handlers (:mod:`service.api.errors`).
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from service.api.envelopes import StudyCreated
from service.api.settings import ApiSettings
from service.store.models import Study
from service.study.schema import StudyDefinition
from worker import dispatch

__all__ = ["resume", "submit"]


def _run_locally(study: Study, settings: ApiSettings) -> None:
    """Start the queued batches of a study without a broker in this server's process pool."""
    if study.status == "queued" and study.executor == "local":
        dispatch.start_local_background(
            study.id, workers=settings.local_workers, db_url=settings.resolved_database_url
        )


def submit(
    session: Session, owner: str, settings: ApiSettings, defn: StudyDefinition
) -> StudyCreated:
    """Store ``defn`` as a study of ``owner``, dispatch or start it; its id and size."""
    study = dispatch.submit_study(session, owner, defn, broker_url=settings.broker_url)
    _run_locally(study, settings)
    return StudyCreated.of(study)


def resume(
    session: Session, owner: str, settings: ApiSettings, study_id: int, force: bool = False
) -> None:
    """Compute the missing cases of study ``study_id`` (:func:`worker.dispatch.resume_study`)."""
    study = dispatch.resume_study(
        session, owner, study_id, broker_url=settings.broker_url, force=force
    )
    _run_locally(study, settings)
