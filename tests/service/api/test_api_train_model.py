"""``GET /studies/{id}/train-model`` on studies planted with known α* results
(tests/train_model_planting.py) that belong to the token's owner: 200 with the store's shape,
``?share=`` and ``?cases=true``, 409 for a study without the train action model (one model, or no
α* stored), 404 for another owner's study, 422 for a share outside (0, 1].

Against the real API server on PostgreSQL (tests/api_fixtures.py), and in process on SQLite
(no services needed).
"""

from __future__ import annotations

import asyncio
import secrets
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest
from train_model_planting import DEFINITION, plant

if TYPE_CHECKING:
    from api_fixtures import ApiStack

pytest_plugins = ["api_fixtures"]

ONE_MODEL = {**DEFINITION, "name": "one-model", "models": ["simplified"]}


def planted_studies(url: str, owner: str) -> dict[str, int]:
    """The owner's three planted studies: with α*, one model only, both models without α*."""
    return {
        "alpha": plant(url, owner)[1],
        "one": plant(url, owner, definition=ONE_MODEL)[1],
        "none": plant(url, owner, with_alpha=False)[1],
        "other": plant(url, f"other-{secrets.token_hex(3)}")[1],
    }


def group(body: dict[str, Any], level: str, name: str = "all") -> dict[str, Any]:
    (g,) = [g for g in body["groups"] if g["level"] == level and g["group"] == name]
    return g


def check_answers(get: Any, ids: dict[str, int]) -> None:
    """The answers of the train-model endpoint for the planted studies (``get(path)``)."""
    r = get(f"/studies/{ids['alpha']}/train-model")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["study_id"] == ids["alpha"] and body["levels"] == ["L1", "L2-I", "sine 200 gal"]
    assert body["conservative_share"] == 0.9 and body["cases"] == []
    assert body["alpha_grid"] == [0.0, 0.3, 0.6, 1.0, 1.5, 2.0]
    rec = group(body, "L1")["recommended"]
    assert rec["alpha"] == pytest.approx(1.1) and rec["share_at_alpha"] == pytest.approx(11 / 12)
    none = group(body, "L2-I")["recommended"]
    assert none["alpha"] is None and "90 %" in none["reason"]
    assert {m["level"] for m in body["maps"]} == set(body["levels"])
    assert len(body["curves"]) == 9
    r = get(f"/studies/{ids['alpha']}/train-model?share=0.5&cases=true")
    assert r.status_code == 200, r.text
    body = r.json()
    assert group(body, "L1")["recommended"]["alpha"] == pytest.approx(0.6)
    assert len(body["cases"]) == 36 and body["cases"][0]["alpha_status"] == "one_root"
    r = get(f"/studies/{ids['one']}/train-model")
    assert r.status_code == 409, r.text
    assert r.json() == {
        "detail": f"study {ids['one']} has only the simplified model: the train action model "
        "needs both models (simplified and detailed)"
    }
    r = get(f"/studies/{ids['none']}/train-model")
    assert r.status_code == 409 and "has no α* stored" in r.json()["detail"]
    assert get(f"/studies/{ids['other']}/train-model").status_code == 404
    assert get(f"/studies/{ids['alpha']}/train-model?share=0").status_code == 422
    assert get(f"/studies/{ids['alpha']}/train-model?share=1.5").status_code == 422


def test_train_model_endpoint_in_process(tmp_path: Path) -> None:
    from sqlalchemy import create_engine

    from service.api.app import create_app
    from service.store import db
    from service.store.tokens import create_token

    url = f"sqlite:///{tmp_path / 'api.db'}"
    db.upgrade(url)
    owner = "tm-local"
    ids = planted_studies(url, owner)
    with db.session_scope(url) as s:
        token = create_token(s, "tm", owner)
    app = create_app(engine=create_engine(url))

    async def run() -> None:
        transport = httpx.ASGITransport(app=app)
        headers = {"Authorization": f"Bearer {token}"}
        async with httpx.AsyncClient(
            transport=transport, base_url="http://app", headers=headers
        ) as client:
            answers = {}
            for path in _paths(ids):
                answers[path] = await client.get(path)
        check_answers(answers.__getitem__, ids)

    asyncio.run(run())
    db.dispose_engines()


def _paths(ids: dict[str, int]) -> list[str]:
    """Every path :func:`check_answers` asks for."""
    a = ids["alpha"]
    return [
        f"/studies/{a}/train-model",
        f"/studies/{a}/train-model?share=0.5&cases=true",
        f"/studies/{ids['one']}/train-model",
        f"/studies/{ids['none']}/train-model",
        f"/studies/{ids['other']}/train-model",
        f"/studies/{a}/train-model?share=0",
        f"/studies/{a}/train-model?share=1.5",
    ]


def test_train_model_endpoint(api_stack: ApiStack) -> None:
    owner = f"tm-{secrets.token_hex(3)}"
    ids = planted_studies(api_stack.db_url, owner)
    with httpx.Client(
        base_url=api_stack.base_url, headers=api_stack.headers(owner), timeout=60
    ) as client:
        check_answers(client.get, ids)
        # the same answer from the cache
        first = client.get(f"/studies/{ids['alpha']}/train-model").json()
        assert client.get(f"/studies/{ids['alpha']}/train-model").json() == first
