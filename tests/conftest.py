"""Shared fixtures: a small synthetic data set and a model set trained on it.

The small set uses the paper protocol with a 2×2×2 start grid (32 training
recordings per action) and few epochs, so it trains in seconds; tests that
need the committed data set read ``recordings/paper-protocol`` directly.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from clp.learning import ModelSet, TrainingConfig, train_model_set
from clp.recordings import Dataset
from clp.synthetic import ProtocolConfig, generate_dataset

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def data_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A temporary ``CLP_HOME``: what the server writes by default stays out of the user's."""
    home = tmp_path_factory.mktemp("clp-home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CLP_HOME", str(home))
        yield home


def small_protocol() -> ProtocolConfig:
    """The paper protocol, smaller: 2×2×2 grid, 4 test recordings per pair."""
    return replace(ProtocolConfig(), grid_points=2, test_per_pair=4)


@pytest.fixture(scope="session")
def small_dataset() -> Dataset:
    return generate_dataset(small_protocol(), seed=3, name="small")


@pytest.fixture(scope="session")
def small_training_config() -> TrainingConfig:
    return TrainingConfig(max_epochs=6, patience=3)


@pytest.fixture(scope="session")
def small_model_set(small_dataset, small_training_config) -> ModelSet:
    return train_model_set(small_dataset, small_training_config, seed=0)
