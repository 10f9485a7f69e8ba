"""The built wheel, installed into a fresh virtual environment outside the repository.

First core only (numpy, scipy, numba, tqdm): ``clp recognize`` runs and the
game's commands say which extra they need. Then ``[game]`` is added to the same
environment and ``clp serve``, started in an empty folder, serves its page and
the packaged data set and keeps what it writes in ``CLP_HOME``. Neither writes
into the environment. The data folder is seeded with a small model set
(training the default one would add half a minute).

Slow (about 70 s: the installs, numba's first compilation); ``make test`` runs
it. The fixtures run the commands in that order and record what happened; the
tests check the records.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from clp.learning import ModelSet
from clp.model_io import save_model_set
from clp.recognition import recognize
from clp.recordings import read_recording
from server.settings import REPO
from server.web.live import free_port

pytestmark = pytest.mark.slow

GOLDEN = REPO / "tests" / "data" / "golden_R_LO.csv"
OPTIONAL_MODULES = ("mujoco", "pinocchio", "viser", "fastapi", "uvicorn", "httpx", "matplotlib")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
    subprocess.run([*pip, "-w", str(out), str(REPO)], check=True)
    (found,) = out.glob("clp_game-*.whl")
    return found


def pip_install(python: Path, requirement: str) -> None:
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q"]
    subprocess.run([*pip, requirement], check=True)


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file below ``folder``: size and modification time."""
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file()
    }


@dataclass
class Install:
    """The environment, the folders the commands run with, and what they did."""

    venv: Path
    home: Path
    empty: Path
    env: dict[str, str]
    runs: dict[str, subprocess.CompletedProcess] = field(default_factory=dict)
    distributions: set[str] = field(default_factory=set)
    importable: list[str] = field(default_factory=list)
    unchanged: bool = False

    def clp(self, *argv: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(self.venv / "bin" / "clp"), *argv],
            cwd=self.empty,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=300,
        )


@pytest.fixture(scope="module")
def core(
    wheel: Path, small_model_set: ModelSet, tmp_path_factory: pytest.TempPathFactory
) -> Install:
    """The wheel alone in a fresh environment; recognize, --version, and two refusals."""
    root = tmp_path_factory.mktemp("install")
    venv, empty = root / "venv", root / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env.update(CLP_HOME=str(root / "data"), CLP_CACHE_DIR=str(root / "cache"))
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    pip_install(python, str(wheel))
    out = Install(venv, root / "data", empty, env)
    listed = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "list", "--format=json"],
        capture_output=True,
        text=True,
        check=True,
    )
    out.distributions = {d["name"].lower() for d in json.loads(listed.stdout)}
    modules = OPTIONAL_MODULES
    probe = f"import importlib.util as u; print(*[m for m in {modules!r} if u.find_spec(m)])"
    found = subprocess.run(
        [str(python), "-c", probe], cwd=empty, env=env, capture_output=True, text=True, check=True
    )
    out.importable = found.stdout.split()
    models = save_model_set(small_model_set, root / "models")
    before = snapshot(venv)
    out.runs["recognize"] = out.clp("recognize", str(models), str(GOLDEN), "--json")
    out.runs["version"] = out.clp("--version")
    out.runs["serve"] = out.clp("serve")
    out.runs["bench server"] = out.clp("bench", "server")
    out.unchanged = snapshot(venv) == before
    return out


def test_core_only_installs_numpy_scipy_numba_and_tqdm(core: Install) -> None:
    assert core.distributions == {"clp-game", "numpy", "scipy", "numba", "llvmlite", "tqdm"}
    assert core.importable == []


def test_core_only_recognizes(core: Install, small_model_set: ModelSet) -> None:
    done = core.runs["recognize"]
    assert done.returncode == 0, done.stderr
    rec = read_recording(GOLDEN, objects=small_model_set.objects)
    objects = {o: rec.object_position(o) for o in small_model_set.objects}
    expected = recognize(small_model_set, rec.t, rec.wrist, objects).decision
    assert expected is not None
    assert json.loads(done.stdout)["decision"]["label"] == expected.label
    assert core.runs["version"].stdout == "clp 0.1.0\n"


def test_core_only_game_commands_name_their_extra(core: Install) -> None:
    for name in ("serve", "bench server"):
        refused = core.runs[name]
        assert refused.returncode == 1, refused.stderr
        assert refused.stderr.endswith("pip install 'clp-game[game]'\n"), refused.stderr
        assert refused.stderr.count("\n") == 1


def test_core_only_writes_nothing_into_the_environment_or_the_working_folder(
    core: Install,
) -> None:
    assert core.unchanged
    assert list(core.empty.iterdir()) == []


@pytest.fixture(scope="module")
def served(core: Install, wheel: Path, small_model_set: ModelSet) -> Iterator[tuple[str, Install]]:
    """``[game]`` added to the environment, then ``clp serve`` in the empty folder; its URL.

    Stopped afterwards, and then nothing may have changed in the environment.
    """
    pip_install(core.venv / "bin" / "python", f"{wheel}[game]")
    save_model_set(small_model_set, core.home / "models" / "paper-protocol")
    before = snapshot(core.venv)
    port, viser_port = free_port(), free_port()
    log = core.home.parent / "serve.log"
    argv = ["serve", "--port", str(port), "--viser-port", str(viser_port)]
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [str(core.venv / "bin" / "clp"), *argv],
            cwd=core.empty,
            env=core.env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + 180
        while True:
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            try:
                if httpx.get(url + "api/health", timeout=2).json().get("status") == "ok":
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        yield url, core
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
    assert snapshot(core.venv) == before, "clp serve wrote into the environment"
    assert list(core.empty.iterdir()) == [], "clp serve wrote into its working folder"


def test_serve_is_healthy_with_the_models_of_clp_home(served: tuple[str, Install]) -> None:
    url, _ = served
    health = httpx.get(url + "api/health").json()
    assert health["status"] == "ok" and health["scene"] is True
    assert health["dataset"] == "small"  # the set seeded in CLP_HOME/models/paper-protocol


def test_serve_serves_its_page_and_the_packaged_data_set(served: tuple[str, Install]) -> None:
    url, _ = served
    page = httpx.get(url)
    assert page.status_code == 200 and "<html" in page.text.lower()
    assert httpx.get(url + "static/app.js").status_code == 200
    listed = httpx.get(url + "api/recordings", params={"split": "test"}).json()
    assert {r["dataset"] for r in listed} == {"paper-protocol"} and len(listed) == 200


def test_serve_stores_uploads_in_clp_home(served: tuple[str, Install]) -> None:
    url, install = served
    upload = httpx.post(
        url + "api/recordings",
        params={"name": "R_LO_upload.csv"},
        content=GOLDEN.read_bytes(),
        headers={"content-type": "text/csv"},
    )
    assert upload.status_code == 201, upload.text
    assert (install.home / "uploads" / "R_LO_upload.csv").is_file()
