"""``worldmodel warmup`` runs every kernel family on tiny inputs and says so, stage by stage,
on stderr (also when stderr is not a terminal)."""

from worldmodel.cli import main


def test_warmup_reports_every_stage(capsys):
    assert main(["warmup"]) == 0
    err = capsys.readouterr().err.splitlines()
    stages = [line for line in err if line.startswith("warm-up ") and "/5:" in line]
    assert len(stages) == 5
    assert err[-1].startswith("warm-up done in")
