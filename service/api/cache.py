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

from sqlalchemy import func, select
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
        self.hits = 0
        self.misses = 0

    def get_or_compute(self, key: Hashable, compute: Callable[[], T]) -> T:
        """The cached answer for ``key``, or ``compute()`` stored under it."""
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                self.hits += 1
                return self._data[key]  # type: ignore[no-any-return]
            self.misses += 1
        value = compute()
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.max_entries:
                self._data.popitem(last=False)
        return value

    def clear(self) -> None:
        """Forget every entry."""
        with self._lock:
            self._data.clear()


def results_state(session: Session, owner: str, study_id: int) -> tuple[Hashable, ...]:
    """The cache key part of a study's results; raises NotFound for another owner's id."""
    from service.execution import get_owned_study
    from service.models import ResultRow

    study = get_owned_study(session, owner, study_id)
    n = session.scalar(select(func.count()).where(ResultRow.study_id == study_id)) or 0
    return (study.id, study.definition_hash, str(study.created_at), int(n))
