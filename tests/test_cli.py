import subprocess
import sys

import deepv2cd
from deepv2cd.cli import main


def test_version_and_help(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert deepv2cd.__version__ in capsys.readouterr().out
    assert main([]) == 0
    assert "usage: deepv2cd" in capsys.readouterr().out


def test_console_script_runs_as_module():
    out = subprocess.run([sys.executable, "-m", "deepv2cd", "--help"], capture_output=True, text=True, check=True)
    assert "deepv2cd" in out.stdout


def test_bad_input_is_one_line_and_exit_2(capsys, monkeypatch):
    import argparse

    from deepv2cd import cli

    def failing(args):
        raise ValueError("frames: expected at least 2, got 1")

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    sub.add_parser("boom").set_defaults(_run=failing)
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["boom"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["deepv2cd boom: error: frames: expected at least 2, got 1"]
