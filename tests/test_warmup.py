"""``worldmodel warmup`` runs every kernel family on tiny inputs and says so, stage by stage,
on stderr (also when stderr is not a terminal)."""

from planning.warmup import _stages
from worldmodel.cli import main


def test_warmup_reports_every_stage(capsys):
    assert main(["warmup"]) == 0
    err = capsys.readouterr().err.splitlines()
    n = len(_stages([]))
    stages = [line for line in err if line.startswith("warm-up ") and f"/{n}:" in line]
    # each stage once, whichever of the two processes ran it
    assert sorted(int(line.split()[1].split("/")[0]) for line in stages) == list(range(1, n + 1))
    assert err[-1].startswith("warm-up done in")
