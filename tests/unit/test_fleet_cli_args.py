"""``heli-fleet`` argument errors: one line on stderr and exit 2, before anything starts (in process)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_tools.cli.fleet import main


def run_main(capsys, *argv: str) -> tuple[int, str]:
    try:
        code = main(list(argv))
    except SystemExit as stop:
        code = stop.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["up", "--vehicles", "0"], "argument --vehicles: 0: must be 1..64"),
    (["up", "--vehicles", "-3"], "argument --vehicles: -3: must be 1..64"),
    (["up", "--vehicles", "1000"], "argument --vehicles: 1000: must be 1..64"),
    (["up", "--vehicles", "four"], "argument --vehicles: expected a whole number, got 'four'"),
    (["up", "--port-offset", "60000"], "argument --port-offset: 60000: must be 0..50895"),
    (["up", "--vehicles-per-process", "0"], "argument --vehicles-per-process: 0: must be 1..64"),
    (["up", "--speed", "fast"], "argument --speed: must be a number > 0, got 'fast'"),
    (["demo", "--port-offset", "-1"], "argument --port-offset: -1: must be 0..50895"),
    (["compose", "--vehicles", "65"], "argument --vehicles: 65: must be 1..64"),
])
def test_a_bad_argument_is_one_line_and_exit_2(capsys, argv: list[str], message: str) -> None:
    code, err = run_main(capsys, *argv)
    assert code == 2
    assert message in err.splitlines()[-1] and "Traceback" not in err


@pytest.mark.parametrize("command", ["sim --scenario paper", "up --vehicles 2", "demo"])
def test_an_out_that_cannot_be_written_is_refused_before_anything_starts(capsys, tmp_path: Path,
                                                                         command: str) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    code, err = run_main(capsys, *command.split(), "--out", str(blocker / "run"))
    assert code == 2
    assert err == f"heli-fleet {command.split()[0]}: --out {blocker / 'run'}: cannot write there (Not a directory)\n"


def test_demo_help_has_a_description(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "The demo: a 4-follower fleet flies the demo mission" in capsys.readouterr().out
