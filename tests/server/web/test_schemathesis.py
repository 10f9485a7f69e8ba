"""schemathesis against a live server: no 5xx, and every response as its schema says.

Bounded for CI: a fixed seed, at most 25 generated requests per operation and
phase (examples, coverage, fuzzing, stateful), no example database. The
server runs with one recognition worker, so bodies go through the worker pool
as in production.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from server.settings import Settings
from server.web.live import LiveServer

CONFIG = Path(__file__).with_name("schemathesis.toml")


def test_the_openapi_spec_holds_under_generated_requests(model_set, tmp_path):
    settings = Settings(
        scene=False,
        port=0,
        recognize_workers=1,
        max_sessions=2,
        uploads_dir=tmp_path / "uploads",
    )
    cli = Path(sys.executable).with_name("schemathesis")
    with LiveServer(settings, model_set) as live:
        run = subprocess.run(
            [
                str(cli),
                "--no-color",
                "--config-file",
                str(CONFIG),
                "run",
                f"{live.url}openapi.json",
                "--max-examples",
                "25",
                "--seed",
                "7",
                "--generation-database",
                "none",
                "--request-timeout",
                "30",
            ],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
    report = run.stdout + run.stderr
    assert run.returncode == 0, report[-6000:]
    assert "API Operations" in report and "failures" not in report.split("SUMMARY")[-1]
