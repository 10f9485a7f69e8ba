"""The server and its model files: a damaged set is refused, and a running server is immune.

The server verifies the model set once, at start-up; its recognition workers
load a private copy of what it verified. Damaging the files later changes
nothing it serves, even when a worker has to be replaced.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from fastapi.testclient import TestClient

from clp.model_io import save_model_set
from server.settings import Settings
from server.web.app import create_app
from tests.server.conftest import body_of


def _damage(folder) -> None:
    lwpr = folder / "L.lwpr.npz"
    data = bytearray(lwpr.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lwpr.write_bytes(bytes(data))
    r = folder / "R.lwpr.npz"
    r.write_bytes(r.read_bytes()[:100])


def test_a_server_does_not_start_on_a_damaged_model_set(model_set, tmp_path):
    folder = save_model_set(model_set, tmp_path / "models")
    _damage(folder)
    settings = Settings(scene=False, port=0, recognize_workers=0, models_dir=folder)
    with pytest.raises(ValueError, match="checksum does not match"):
        with TestClient(create_app(settings)):
            pass


def test_clp_serve_refuses_a_damaged_model_set_in_one_clear_line(model_set, tmp_path):
    folder = save_model_set(model_set, tmp_path / "models")
    _damage(folder)
    env = {**os.environ, "CLP_MODELS": str(folder), "CLP_SCENE": "0"}
    run = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--port", "0"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert run.returncode == 1, run.stderr[-2000:]
    assert "cannot load the models" in run.stderr and "checksum does not match" in run.stderr
    assert "Traceback" not in run.stderr


def test_a_running_server_keeps_its_models_when_the_files_change(
    model_set, tmp_path, recognized_right
):
    folder = save_model_set(model_set, tmp_path / "models")
    settings = Settings(scene=False, port=0, recognize_workers=1, models_dir=folder)
    with TestClient(create_app(settings)) as client:
        before = client.post("/api/recognize", json=body_of(recognized_right))
        assert before.status_code == 200
        _damage(folder)
        (folder / "B.lwpr.npz").unlink()
        # A new worker must start: it loads the server's copy, not the damaged files.
        workers = client.app.state.clp.workers
        (worker,) = workers._ready
        os.kill(worker.process.pid, signal.SIGKILL)
        deadline = time.monotonic() + 120
        while True:
            ready = workers._ready
            if ready and ready[0] is not worker and ready[0].process.is_alive():
                break
            assert time.monotonic() < deadline, "no replacement worker"
            client.get("/api/health")
            time.sleep(0.1)
        after = client.post("/api/recognize", json=body_of(recognized_right))
        assert after.status_code == 200 and after.content == before.content
        assert client.get("/api/models").json()["actions"] == list(model_set.actions)
