"""Fixtures of the server tests: the app on a small trained model set, and test recordings.

The model set is the shared ``small_model_set`` of ``tests/conftest.py`` (a
small synthetic protocol data set, few epochs); the recordings are the
committed ``recordings/paper-protocol`` test split.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient

from clp.learning import ModelSet
from clp.recognition import recognize
from clp.recordings import Recording
from server.game.catalogue import Catalogue
from server.game.game import CycleResult
from server.settings import REPO, Settings
from server.web.app import create_app

PAPER = REPO / "recordings" / "paper-protocol"

#: A decided, right cycle (events and panel tests).
CYCLE = CycleResult(
    index=1,
    name="test/R_LO_03",
    truth="R(LO)",
    truth_source="label",
    decision="R(LO)",
    decision_t=0.4,
    fraction=0.3,
    blinked=True,
    counter_action="L",
    arm="left",
    reach_error=0.01,
    reach_time=0.8,
)


@pytest.fixture(scope="session")
def model_set(small_model_set: ModelSet) -> ModelSet:
    return small_model_set


@pytest.fixture(scope="session")
def catalogue() -> Catalogue:
    return Catalogue(REPO / "recordings")


@pytest.fixture(scope="session")
def paper_test(catalogue: Catalogue) -> list[Recording]:
    """Two test recordings of every hypothesis of ``recordings/paper-protocol``."""
    entries = [
        e for e in catalogue.ordered() if e.dataset == "paper-protocol" and e.split == "test"
    ]
    picked: dict[str, list] = {}
    for e in entries:
        if len(picked.setdefault(e.label, [])) < 2:
            picked[e.label].append(e)
    return [e.read() for es in picked.values() for e in es]


def objects_of(rec: Recording) -> dict[str, np.ndarray]:
    return {o: rec.object_position(o) for o in ("LO", "RO")}


@pytest.fixture(scope="session")
def recognized_right(model_set: ModelSet, paper_test: list[Recording]) -> Recording:
    """A test recording the model set recognizes correctly (batch recognizer)."""
    for rec in paper_test:
        d = recognize(model_set, rec.t, rec.wrist, objects_of(rec)).decision
        if d is not None and d.label == rec.label:
            return rec
    pytest.fail("the small model set recognizes none of the picked test recordings")


def body_of(rec: Recording, **extra: object) -> dict:
    """The JSON body of POST /api/recognize for a recording."""
    return {
        "t": rec.t.tolist(),
        "wrist": [None if np.isnan(w).any() else w.tolist() for w in rec.wrist],
        "objects": {k: v.tolist() for k, v in objects_of(rec).items()},
        **extra,
    }


@pytest.fixture
def make_client(model_set: ModelSet) -> Iterator[Callable[..., TestClient]]:
    """Build a TestClient (started) with settings overrides; stopped after the test."""
    clients: list[TestClient] = []

    def make(**overrides: object) -> TestClient:
        s = Settings(
            scene=False, port=0, viser_port=0, max_sessions=3, recognize_workers=0
        ).replace(**overrides)
        c = TestClient(create_app(s, model_set))
        c.__enter__()
        clients.append(c)
        return c

    yield make
    for c in clients:
        c.__exit__(None, None, None)


@pytest.fixture
def client(make_client: Callable[..., TestClient]) -> TestClient:
    return make_client()
