"""The headless client against a live server: same success rate as ``clp evaluate``."""

from __future__ import annotations

import json

import pytest

from clp.evaluation import Condition, evaluate
from clp.recognition import RecognitionConfig
from server.client import GameClient, expand_paths, label_of, load_recording, summary
from server.settings import Settings
from server.web.live import LiveServer
from tests.server.conftest import PAPER


@pytest.fixture(scope="module")
def live(model_set):
    with LiveServer(
        Settings(scene=False, port=0, viser_port=0, max_sessions=2, recognize_workers=0), model_set
    ) as s:
        yield s


def test_labels_come_from_the_manifest():
    assert label_of(PAPER / "test" / "R_LO_03.csv") == ("R", "LO")
    assert label_of(PAPER / "train" / "T_RO_p04_r1.csv") == ("T", "RO")
    rec = load_recording(PAPER / "test" / "B_RO_07.csv")
    assert rec.name == "test/B_RO_07" and rec.label == "B(RO)"
    paths = expand_paths([PAPER])
    assert len(paths) == 200 and all(p.parent.name == "test" for p in paths)
    with pytest.raises(ValueError, match=r"without a manifest\.json"):
        expand_paths([PAPER / "test"])


def test_client_success_rate_equals_evaluate(live, model_set, paper_test):
    with GameClient(live.url) as client:
        results = [client.play(rec, realtime=False) for rec in paper_test]
    # The game's actor rests at the goal after the reach: the same as observing the rest,
    # with a decision after the reach's end counted as late.
    config = RecognitionConfig(threshold=4.0)
    expected = evaluate(model_set, paper_test, Condition(observe_rest=True), config)
    out = summary(results)
    assert out["n"] == expected.n == len(paper_test)
    assert out["success_rate"] == expected.success_rate
    assert out["undecided"] == expected.undecided
    assert out["late"] == expected.late
    # In time the decisions are those of the paper's protocol (observation cut at the end).
    assert out["success_rate"] == evaluate(model_set, paper_test, Condition(), config).success_rate
    for result, outcome in zip(results, expected.outcomes, strict=True):
        assert result.name == outcome.name
        assert result.truth == outcome.true_label
        assert result.decision == outcome.predicted_label
        assert result.blinked == (outcome.predicted_label is not None)
        if outcome.decision_fraction is not None:
            assert result.fraction == pytest.approx(outcome.decision_fraction, abs=1e-9)
    assert all(
        any(v in r.describe() for v in ("right", "wrong", "late", "undecided")) for r in results
    )


def test_realtime_play_takes_the_recording_time(live, recognized_right):
    with GameClient(live.url) as client:
        result = client.play(recognized_right, realtime=True)
    assert result.wall_s >= recognized_right.duration * 0.95
    assert result.decision == recognized_right.label and result.blinked


def _client_command(argv: list[str]) -> int:
    import argparse

    from server.cli.commands import client

    parser = argparse.ArgumentParser(prog="clp")
    client.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_command_line_json(live, capsys):
    main = _client_command
    files = [str(PAPER / "test" / n) for n in ("L_LO_00.csv", "R_RO_01.csv")]
    assert main(["client", "play", "--server", live.url, "--fast", "--json", *files]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 2 and 0 <= out["success_rate"] <= 1
    assert [r["name"] for r in out["results"]] == ["test/L_LO_00", "test/R_RO_01"]
    assert main(["client", "play", "--server", live.url, "--fast", files[0]]) == 0
    text = capsys.readouterr().out
    assert "test/L_LO_00 [L(LO)]" in text and "1 played" in text


def test_a_full_server_is_reported(live):
    first = GameClient(live.url)
    second = GameClient(live.url)
    try:
        with pytest.raises(RuntimeError, match="the server is full"):
            GameClient(live.url)
    finally:
        first.close()
        second.close()
