"""A small in-process cache of result-query answers, keyed on the state of a study's results.

Results are only ever added to a study (workers upsert the same values on redelivery), so an
answer computed from a study's results stays valid while the number of stored results is the
same. The key is (study id, definition hash, creation time, results stored, query, parameters):
a finished study is computed once per process, a running one again whenever results arrive, and
a deleted study's entry can never be hit (the id lookup answers 404 first).

:func:`correlation_answer` and :func:`ratio_answer` are the cached result queries the routes
call; :class:`Warmer` with :func:`warm_job` computes them for finished studies in the
background (:func:`warm_finished`), before the dashboard asks.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar, cast

from sqlalchemy.orm import Session, sessionmaker

from service.api.envelopes import CorrelationAnswer, RatioAnswer
from service.store.result_grids import correlation_grid, ratio_grid
from service.store.studies import get_owned_study
from service.store.study_reads import StudySummary

T = TypeVar("T")


class ResultCache:
    """A thread-safe LRU of at most ``max_entries`` answers."""

    def __init__(self, max_entries: int = 64) -> None:
        if max_entries < 1:
            raise ValueError(f"max_entries: {max_entries}; must be >= 1")
        self.max_entries = max_entries
        self._data: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()
        self._inflight: dict[Hashable, threading.Event] = {}
        self.hits = 0
        self.misses = 0

    def get_or_compute(self, key: Hashable, compute: Callable[[], T]) -> T:
        """The cached answer for ``key``, or ``compute()`` stored under it.

        Concurrent callers of one missing key compute it once: the others wait for the first.
        """
        while True:
            with self._lock:
                if key in self._data:
                    self._data.move_to_end(key)
                    self.hits += 1
                    return cast(T, self._data[key])
                pending = self._inflight.get(key)
                if pending is None:
                    self._inflight[key] = threading.Event()
                    self.misses += 1
                    break
            pending.wait(timeout=120.0)  # then look again (or compute, if the first failed)
        try:
            value = compute()
            with self._lock:
                self._data[key] = value
                self._data.move_to_end(key)
                while len(self._data) > self.max_entries:
                    self._data.popitem(last=False)
            return value
        finally:
            with self._lock:
                self._inflight.pop(key).set()

    def study_answer(
        self,
        session: Session,
        owner: str,
        study_id: int,
        query: str,
        params: Hashable,
        compute: Callable[[], T],
    ) -> T:
        """The answer of ``query`` with ``params`` on study ``study_id``, keyed on
        :func:`results_state` (NotFound for another owner's id) then computed or cached."""
        key = (*results_state(session, owner, study_id), query, params)
        return self.get_or_compute(key, compute)

    def clear(self) -> None:
        """Forget every entry."""
        with self._lock:
            self._data.clear()


def results_state(session: Session, owner: str, study_id: int) -> tuple[Hashable, ...]:
    """The cache key part of a study's results; raises NotFound for another owner's id."""
    study = get_owned_study(session, owner, study_id)
    return (study.id, study.definition_hash, str(study.created_at), study.n_results)


class Warmer:
    """Computes the answers of finished studies in the background, once, before they are asked.

    ``warm(owner, study_id)`` queues ``job(owner, study_id)`` on one background thread unless it
    was queued before for that study; the job fills the :class:`ResultCache` (errors are logged).
    """

    def __init__(self, job: Callable[[str, int], None]) -> None:
        self._job = job
        self._seen: set[tuple[str, int]] = set()
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="railquake-warm")

    def warm(self, owner: str, study_id: int) -> bool:
        """Queue the job for ``study_id`` (True) unless it was queued before (False)."""
        with self._lock:
            if (owner, study_id) in self._seen:
                return False
            if len(self._seen) > 10_000:
                self._seen.clear()
            self._seen.add((owner, study_id))
        self._pool.submit(self._run, owner, study_id)
        return True

    def _run(self, owner: str, study_id: int) -> None:
        try:
            self._job(owner, study_id)
        except Exception:  # noqa: BLE001 - a deleted study, a database hiccup: the route retries
            logging.getLogger("railquake.api").warning(
                "warming the result cache of study %s failed", study_id, exc_info=True
            )

    def shutdown(self) -> None:
        """Stop the background thread (queued jobs are dropped)."""
        self._pool.shutdown(wait=False, cancel_futures=True)


def correlation_answer(
    session: Session, cache: ResultCache, owner: str, study_id: int, amplitude: float | None
) -> CorrelationAnswer:
    """The correlation grids of a study (only ``amplitude``, gal, if given), from the cache or
    :func:`service.store.result_grids.correlation_grid`."""

    def compute() -> CorrelationAnswer:
        return CorrelationAnswer(grids=correlation_grid(session, owner, study_id, amplitude))

    return cache.study_answer(session, owner, study_id, "correlation", amplitude, compute)


def ratio_answer(
    session: Session, cache: ResultCache, owner: str, study_id: int, motion: str | None
) -> RatioAnswer:
    """The ratio grids of a study (only ``motion``, if given), from the cache or
    :func:`service.store.result_grids.ratio_grid`."""

    def compute() -> RatioAnswer:
        return RatioAnswer(grids=ratio_grid(session, owner, study_id, motion))

    return cache.study_answer(session, owner, study_id, "ratios", motion, compute)


def warm_job(factory: sessionmaker[Session], cache: ResultCache) -> Callable[[str, int], None]:
    """The :class:`Warmer` job: a finished study's correlation and ratio grids into ``cache``."""

    def job(owner: str, study_id: int) -> None:
        with factory() as session:
            correlation_answer(session, cache, owner, study_id, None)
            ratio_answer(session, cache, owner, study_id, None)

    return job


def warm_finished(warmer: Warmer | None, owner: str, studies: Iterable[StudySummary]) -> None:
    """Queue the warm-up of each finished study (every result stored) among ``studies``."""
    if warmer is None:
        return
    for s in studies:
        if s.status == "done" and s.n_results == s.n_cases:
            warmer.warm(owner, s.id)
