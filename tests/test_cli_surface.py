"""The command surface of interfaces.md is all there, with --help on every subcommand."""

import pytest

from worldmodel.cli import main

COMMANDS = ["fit", "fit-segment", "mesh", "plan", "bench", "preview", "hull", "export", "demo"]


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for c in COMMANDS:
        assert c in out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert "usage: worldmodel " + command in capsys.readouterr().out


def test_usage_error_is_one_line_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]
