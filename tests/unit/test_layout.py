"""The tree's shape: short modules with short docstrings, no dated or issue lines outside
the benchmark page and the changelog, and test modules that share only tests/support."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("service", "planner", "sim_bridge", "wire")
MAX_DOCSTRING_LINES = 5
MAX_MODULE_LINES = 500

_MONTHS = ("January|February|March|April|May|June|July|August|September|October|"
           "November|December|Jan|Feb|Mar|Apr|Jun|Jul|Aug|Sept|Sep|Oct|Nov|Dec")
# A calendar date, a month with its year, or an issue number ("issue 10", "#23").
DATED_OR_ISSUE = re.compile(
    r"\b(19|20)\d\d-[01]\d-[0-3]\d\b"
    rf"|\b({_MONTHS})\.?\s+(\d{{1,2}}(st|nd|rd|th)?,?\s+)?(19|20)\d\d\b"
    rf"|\b\d{{1,2}}(st|nd|rd|th)?\s+({_MONTHS})\.?,?\s+(19|20)\d\d\b"
    r"|\bissues?\s*#?\s*\d+"
    r"|(?<![\w&/#'\"])#[1-9]\d*\b",
    re.IGNORECASE,
)


def _package_modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _checked_text_files() -> list[Path]:
    code = [p for p in ROOT.rglob("*.py")
            if not {"tests", ".venv", ".git", "build"} & set(p.relative_to(ROOT).parts)]
    docs = [p for p in (ROOT / "docs").glob("*.md") if p.name != "bench.md"]
    other = [ROOT / "pyproject.toml",
             *(p for d in ("systemd", "examples") for p in (ROOT / d).rglob("*") if p.is_file())]
    return sorted(code + docs + other)


def test_every_module_has_a_short_docstring():
    bad = []
    for path in _package_modules():
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")), clean=True)
        if not doc:
            bad.append(f"{_rel(path)}:1: no module docstring")
            continue
        lines = len(doc.strip().splitlines())
        if lines > MAX_DOCSTRING_LINES:
            bad.append(f"{_rel(path)}:1: docstring of {lines} lines "
                       f"(at most {MAX_DOCSTRING_LINES}: name the module's one job)")
    assert not bad, "\n".join(bad)


def test_no_module_is_over_the_length_limit():
    bad = []
    for path in _package_modules():
        lines = len(path.read_text(encoding="utf-8").splitlines())
        if lines > MAX_MODULE_LINES:
            bad.append(f"{_rel(path)}: {lines} lines (at most {MAX_MODULE_LINES}: split it)")
    assert not bad, "\n".join(bad)


def test_no_dated_line_or_issue_number_outside_the_bench_page():
    bad = []
    for path in _checked_text_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            m = DATED_OR_ISSUE.search(line)
            if m:
                bad.append(f"{_rel(path)}:{number}: {m.group(0)!r} in {line.strip()[:90]!r}")
    assert not bad, ("dated figures go to docs/bench.md, history to CHANGELOG.md, issue "
                     "numbers to commit bodies:\n" + "\n".join(bad))


def test_the_pattern_catches_dates_and_issue_numbers_and_not_versions():
    caught = ["measured 2026-12-15 on", "December 2026", "21 Dec 2026", "see issue 10",
              "fixes #23", "(Issues #4)"]
    passed = ["JSON Schema draft 2020-12", "online #0", "colour #1f77b4", "x = a#b",
              "skywalker_2013", "ArduPlane 4.7.0-dev", "SRx_ group"]
    assert all(DATED_OR_ISSUE.search(s) for s in caught), caught
    assert not any(DATED_OR_ISSUE.search(s) for s in passed), [
        s for s in passed if DATED_OR_ISSUE.search(s)]


def _test_modules() -> list[Path]:
    return sorted(p for p in (ROOT / "tests").rglob("*.py")
                  if "support" not in p.relative_to(ROOT / "tests").parts)


def test_no_test_module_imports_another():
    names = {p.stem for p in _test_modules()} - {"__init__"}
    bad = []
    for path in _test_modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [(a.name, node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                targets = [(node.module, node.lineno)]
            elif isinstance(node, ast.ImportFrom):  # from . import x
                targets = [(a.name, node.lineno) for a in node.names]
            else:
                continue
            for module, line in targets:
                parts = module.split(".")
                if parts[0] == "support" or parts[:2] == ["tests", "support"]:
                    continue
                if parts[0] == "tests" or parts[-1] in names or parts[0] in names:
                    bad.append(f"{_rel(path)}:{line}: imports {module} (share it through "
                               "tests/support)")
    assert not bad, "\n".join(bad)
