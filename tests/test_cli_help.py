"""Every registered subcommand, at every depth, answers --help with exit code 0."""

from __future__ import annotations

import argparse

import pytest

from himemvln.cli.main import build_parser, main


def _command_paths(
    parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
) -> list[tuple[str, ...]]:
    paths = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths.append((*prefix, name))
                paths.extend(_command_paths(sub, (*prefix, name)))
    return paths


COMMANDS = _command_paths(build_parser())


def test_commands_are_registered() -> None:
    assert ("dataset",) in COMMANDS and ("dataset", "inspect") in COMMANDS
    assert ("score",) in COMMANDS


@pytest.mark.parametrize("path", [(), *COMMANDS], ids=lambda p: " ".join(p) or "himemvln")
def test_help_exits_zero(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*path, "--help"])
    assert exc.value.code in (0, None)
    assert "usage:" in capsys.readouterr().out
