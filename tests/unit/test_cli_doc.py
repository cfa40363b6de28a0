"""``docs/cli.md`` names every subcommand and option of the four console commands.

Each entry point's parser runs ``--help`` in process (``main([..., "--help"])``, catching the
``SystemExit`` argparse raises; no subprocess); the subcommands found in its usage line are walked
the same way.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CLI_DOC = ROOT / "docs" / "cli.md"
ENTRY_POINTS = {
    "heli-gcs": "gcs_tools.cli.gcs",
    "heli-fleet": "gcs_tools.cli.fleet",
    "heli-fcs": "fcs.cli",
    "heli-sitl": "sitl.cli",
}
SUBCOMMANDS = re.compile(r"\{([\w,-]+)\}\s+\.\.\.")  # how argparse shows a subparser in a usage line
OPTION = re.compile(r"(?<![\w-])(--?[A-Za-z][\w-]*)")


def help_text(module: str, args: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            status = importlib.import_module(module).main([*args, "--help"])
        except SystemExit as stop:  # argparse's way; heli-sitl catches it and returns the status
            status = stop.code
    assert status in (0, None), f"{module} {args} --help exited with {status}"
    return out.getvalue()


def walk(module: str, args: tuple[str, ...] = ()):
    """Yield (subcommand path, --help output) for the parser and every subparser below it."""
    text = help_text(module, list(args))
    yield args, text
    usage = text.split("\n\n", 1)[0]
    match = SUBCOMMANDS.search(usage)
    if match:
        for name in match.group(1).split(","):
            yield from walk(module, (*args, name))


def options(text: str) -> set[str]:
    """Every option of a --help output: those in its usage line and those it lists."""
    usage, _, rest = text.partition("\n\n")
    found = set(OPTION.findall(usage))
    for line in rest.splitlines():
        if line.startswith("  -"):  # "  -h, --help    show ...": the flags end at the first double space
            found.update(OPTION.findall(line[2:].split("  ", 1)[0]))
    return found


def appears(token: str, text: str) -> bool:
    return re.search(rf"(?<![\w-]){re.escape(token)}(?![\w-])", text) is not None


@pytest.mark.parametrize("prog", sorted(ENTRY_POINTS))
def test_cli_doc_names_every_subcommand_and_option(prog: str):
    doc = " ".join(CLI_DOC.read_text(encoding="utf-8").split())  # usage lines wrap; compare with one space
    missing = []
    walked = list(walk(ENTRY_POINTS[prog]))
    for args, text in walked:
        command = " ".join((prog, *args))
        if command not in doc:
            missing.append(command)
        missing += [f"{command} {option}" for option in sorted(options(text)) if not appears(option, doc)]
    assert not missing, f"docs/cli.md lacks: {missing}"
    assert len(walked) >= (1 if prog == "heli-fcs" else 3)


def test_the_walk_finds_nested_subcommands():
    paths = {args for args, _ in walk("gcs_tools.cli.gcs")}
    assert {("formation", "set"), ("leader", "figure8"), ("param", "diff"), ("web",)} <= paths
    assert "--replay" in options(help_text("gcs_tools.cli.gcs", ["web"]))
