"""The conventions of the ``clp`` command line (``server/cli.py``)."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from server.cli import command_line as cli


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    skip = (argparse._HelpAction, argparse._SubParsersAction)
    return [a for a in parser._actions if not isinstance(a, skip)]


def test_every_command_has_a_description_and_every_option_a_help_with_its_default():
    parsers = dict(cli.walk(cli.build_parser()))
    assert {"clp train", "clp recognize", "clp evaluate", "clp bench server"} <= set(parsers)
    missing = []
    for path, parser in parsers.items():
        if path != "clp" and not (parser.description or "").strip():
            missing.append(f"{path}: no description")
        formatter = parser._get_formatter()
        for action in _options(parser):
            name = "/".join(action.option_strings) or action.dest
            if not (action.help or "").strip():
                missing.append(f"{path} {name}: no help")
                continue
            text = formatter._get_help_string(action) or ""
            stated = action.default in (None, False, argparse.SUPPRESS, [], "")
            if action.option_strings and not stated and "default" not in text:
                missing.append(f"{path} {name}: default {action.default!r} not in its help")
        parser.format_help()  # every help renders
    assert missing == []


def test_every_subcommand_is_listed_with_a_help():
    for path, parser in cli.walk(cli.build_parser()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                listed = {a.dest: a.help for a in action._choices_actions}
                assert set(listed) == set(action.choices), path
                assert all(listed.values()), path


def test_help_explains_upsilon_and_the_exit_status():
    text = cli.build_parser().format_help()
    assert "Υ (upsilon) is the decision threshold" in text and "rs_top1 / rs_top2" in text
    assert "1 data or runtime error, 2 usage error" in text


def test_building_the_parser_imports_no_numerical_or_web_package():
    code = (
        "import sys\n"
        "from server.cli import build_parser\n"
        "build_parser().format_help()\n"
        "heavy = ('numpy', 'scipy', 'numba', 'clp', 'fastapi', 'httpx', 'uvicorn', 'mujoco')\n"
        "print(','.join(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_clp_alone_prints_the_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: clp") and "train" in err


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith("clp ")


def test_a_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["evaluate", "--threshold", "four", "models", "data"])
    assert exit_.value.code == 2
    assert "invalid float value: 'four'" in capsys.readouterr().err


def test_a_data_error_exits_1_with_one_line(tmp_path, capsys):
    recording = tmp_path / "R_LO_00.csv"
    assert cli.main(["recognize", str(tmp_path / "no-models"), str(recording)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("clp: error: ") and err.count("\n") == 1 and "Traceback" not in err


def test_verbose_adds_the_traceback_of_an_error(tmp_path, capsys):
    assert cli.main(["-v", "recognize", str(tmp_path / "none"), str(tmp_path / "x.csv")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and err.rstrip().splitlines()[-1].startswith("clp: error: ")


def test_a_missing_extra_names_the_pip_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "uvicorn", None)  # `import uvicorn` now fails
    assert cli.main(["serve", "--no-scene"]) == 1
    err = capsys.readouterr().err
    assert err == (
        "clp: error: clp serve needs the [game] extra (uvicorn is not installed): "
        "pip install 'clp-game[game]'\n"
    )


def test_a_missing_extra_while_parsing_a_deferred_command(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "httpx", None)
    monkeypatch.delitem(sys.modules, "server.cli.bench.server", raising=False)
    assert cli.main(["bench", "server", "--help"]) == 1
    assert capsys.readouterr().err == (
        "clp: error: this command needs the [game] extra (httpx is not installed): "
        "pip install 'clp-game[game]'\n"
    )


def test_every_extra_names_modules_the_project_lists():
    import tomllib

    from server.settings import REPO

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert set(cli.EXTRAS.values()) <= set(extras)
