"""A small in-process cache of result-query answers, keyed on the state of a study's results.

Results are only ever added to a study (workers upsert the same values on redelivery), so an
answer computed from a study's results stays valid while the number of stored results is the
same. The key is (study id, definition hash, creation time, results stored, query, parameters):
a finished study is computed once per process, a running one again whenever results arrive, and
a deleted study's entry can never be hit (the id lookup answers 404 first).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, TypeVar

from sqlalchemy.orm import Session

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
                    return self._data[key]  # type: ignore[no-any-return]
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
    from service.execution import get_owned_study

    study = get_owned_study(session, owner, study_id)
    return (study.id, study.definition_hash, str(study.created_at), study.n_results)


class Warmer:
    """Computes the answers of finished studies in the background, once, before they are asked.

    ``warm(owner, study_id)`` queues ``job(owner, study_id)`` on one background thread unless it
    was queued before for that study; the job fills the :class:`ResultCache` (errors are logged).
    """

    def __init__(self, job: Callable[[str, int], None]) -> None:
        from concurrent.futures import ThreadPoolExecutor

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
        import logging

        try:
            self._job(owner, study_id)
        except Exception:  # noqa: BLE001 - a deleted study, a database hiccup: the route retries
            logging.getLogger("railquake.api").warning(
                "warming the result cache of study %s failed", study_id, exc_info=True
            )

    def shutdown(self) -> None:
        """Stop the background thread (queued jobs are dropped)."""
        self._pool.shutdown(wait=False, cancel_futures=True)
