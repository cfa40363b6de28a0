"""The docs resolve inside the repository.

A citation "theory N.M" anywhere in the repository (code, data files, docs) names section N.M of
``docs/theory.md``, and "conventions.md section N" section N of ``docs/conventions.md``; every
``docs/NAME.md`` named anywhere exists; and no page of the docs (``README.md``, ``docs/*.md``)
points at a file outside the repository. Reads files only.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
SUFFIXES = {".py", ".md", ".toml", ".yaml", ".yml", ".js", ".html", ".cfg", ".txt"}
SKIP_DIRS = {"__pycache__", "runs", "build", "dist", "node_modules"}

NUMBER = r"\d+(?:\.\d+)?"
# "theory 13.1", "theory 10 item 9", "theory.md section 2.6", "theory sections 5.5, 6.2 and 8", "theory 1.3/1.4"
THEORY = re.compile(
    rf"\btheory(?:\.md)?,?\s+(?:sections?\s+|§\s*)?({NUMBER}(?:(?:,\s*|\s+and\s+|\s+to\s+|/){NUMBER})*)"
)
CONVENTIONS = re.compile(r"\bconventions(?:\.md)?`?,?\s+sections?\s+(\d+(?:\.\d+)?)")
DOC_PATH = re.compile(r"(?<![\w/.-])docs/[\w./-]*?\.md\b")
HEADING = re.compile(rf"^#{{2,4}}\s+({NUMBER})\.?\s", re.MULTILINE)
# Backticked or linked paths in the docs that end in .md, and the text that always leaves the repository.
MD_REFERENCE = re.compile(r"`([^`\s*]+\.md)`|\]\(([^)\s#]+\.md)(?:#[^)]*)?\)")
OUTSIDE = re.compile(r"(?<!\.)\.\./|\bshared/docs/|/work/")  # "../" but not the ellipsis ".../"


def repository_files() -> list[Path]:
    files = []
    for path in ROOT.rglob("*"):
        parts = path.relative_to(ROOT).parts
        if any(p.startswith(".") or p in SKIP_DIRS or p.endswith(".egg-info") for p in parts[:-1]):
            continue
        if path.is_file() and path.suffix in SUFFIXES and path != Path(__file__).resolve():
            files.append(path)
    return files


def sections(page: Path) -> set[str]:
    return set(HEADING.findall(page.read_text(encoding="utf-8")))


def cited(pattern: re.Pattern[str], text: str) -> list[str]:
    return [n for m in pattern.finditer(text) for n in re.findall(NUMBER, m.group(1))]


def doc_pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def test_theory_has_the_numbered_sections():
    found = sections(DOCS / "theory.md")
    assert {str(n) for n in range(19)} <= found
    assert {"2.6", "3.3", "4.4", "5.6", "6.4", "7.5", "9.3", "10.1", "10.13", "13.5"} <= found


def test_every_theory_citation_names_an_existing_section():
    found = sections(DOCS / "theory.md")
    missing = [
        f"{path.relative_to(ROOT)}: theory {number}"
        for path in repository_files()
        for number in cited(THEORY, path.read_text(encoding="utf-8", errors="replace"))
        if number not in found
    ]
    assert not missing, missing


def test_every_conventions_citation_names_an_existing_section():
    found = sections(DOCS / "conventions.md")
    assert {"1", "2", "3", "4", "5"} <= found
    missing = [
        f"{path.relative_to(ROOT)}: conventions section {number}"
        for path in repository_files()
        for number in cited(CONVENTIONS, path.read_text(encoding="utf-8", errors="replace"))
        if number not in found
    ]
    assert not missing, missing


def test_every_named_doc_exists():
    missing = sorted(
        {
            f"{path.relative_to(ROOT)}: {name}"
            for path in repository_files()
            for name in DOC_PATH.findall(path.read_text(encoding="utf-8", errors="replace"))
            if not (ROOT / name).is_file()
        }
    )
    assert not missing, missing


@pytest.mark.parametrize("page", doc_pages(), ids=lambda p: p.name)
def test_docs_point_only_inside_the_repository(page: Path):
    text = page.read_text(encoding="utf-8")
    outside = [m.group(0) for m in OUTSIDE.finditer(text)]
    assert not outside, f"{page.name} points outside the repository: {outside}"
    unresolved = []
    for match in MD_REFERENCE.finditer(text):
        name = match.group(1) or match.group(2)
        candidates = [ROOT / name, page.parent / name, DOCS / name]
        if not any(c.resolve().is_relative_to(ROOT) and c.is_file() for c in candidates):
            unresolved.append(name)
    assert not unresolved, f"{page.name} names .md files that are not in the repository: {unresolved}"


def test_the_checks_catch_what_they_should():
    assert cited(THEORY, "see theory 13.1. and theory sections 5.5, 6.2 and 8") == ["13.1", "5.5", "6.2", "8"]
    assert cited(THEORY, "theory.md section 2.6; theory 10 item 9") == ["2.6", "10"]
    assert cited(CONVENTIONS, "(conventions.md section 3)") == ["3"]
    assert "99.9" not in sections(DOCS / "theory.md")
    assert OUTSIDE.search("`../shared/docs/conventions.md`")
    assert not OUTSIDE.search("--summary .../world_summary.json")
    assert DOC_PATH.findall("see docs/nowhere.md, not shared/docs/theory.md") == ["docs/nowhere.md"]
