"""Every Markdown file the code and the docs cite exists in the repository.

A citation is a relative Markdown link to a ``.md`` file (``[text](../schemas/README.md#keys)``),
resolved against the citing file's folder, or a bare path ending in ``.md`` (``docs/design.md``
in a docstring, ``schemas/README.md`` in prose), resolved against the repository root or, failing
that, the citing file's folder; a bare path that starts with ``./`` or ``../`` is relative to the
citing file's folder only. URLs are not citations of the repository's files.
"""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: where citations are looked for: these folders (``.py`` and ``.md`` files), and the files
SCANNED_DIRS = ("service", "lab", "docs", "schemas", "deploy")
SCANNED_FILES = ("README.md",)
SKIPPED_PARTS = ("__pycache__", ".pytest_cache", "node_modules")

#: ``[text](target)`` or ``[text](<target> "title")``
_LINK = re.compile(r"\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"\n]*\")?\s*\)")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
#: a path ending in .md that is not part of a longer path, a URL or a word
_BARE = re.compile(r"(?<![\w./:\\-])((?:\.{1,2}/)*[\w-][\w.-]*(?:/[\w.-]+)*\.md)(?![\w/])")


def _inside_repo(path: Path) -> bool:
    try:
        path.resolve().relative_to(REPO)
    except ValueError:
        return False
    return True


def _exists(path: Path) -> bool:
    return _inside_repo(path) and path.is_file()


def broken_citations(text: str, citing: Path) -> list[tuple[int, str]]:
    """``(line, cited path)`` of every Markdown file ``text`` (the contents of ``citing``) cites
    that is not a file of the repository."""
    folder = citing.parent
    broken: list[tuple[int, str]] = []

    def line_of(pos: int) -> int:
        return text.count("\n", 0, pos) + 1

    def link(match: re.Match) -> str:
        target = match.group(1)
        path = re.split(r"[#?]", target, maxsplit=1)[0]
        if path.endswith(".md") and not _SCHEME.match(target) and not target.startswith(("#", "/")):
            if not _exists(folder / path):
                broken.append((line_of(match.start()), target))
        # The target is checked: blank it (a link is one line) and leave the link's text to the bare scan.
        return match.group(0)[: match.start(1) - match.start()] + " " * (match.end() - match.start(1))

    rest = _LINK.sub(link, text)
    for match in _BARE.finditer(rest):
        cited = match.group(1)
        relative = cited.startswith(("./", "../"))
        if not (_exists(folder / cited) or (not relative and _exists(REPO / cited))):
            broken.append((line_of(match.start()), cited))
    return sorted(broken)


def _scanned() -> list[Path]:
    files = [REPO / name for name in SCANNED_FILES]
    for directory in SCANNED_DIRS:
        for path in sorted((REPO / directory).rglob("*")):
            if path.suffix in (".py", ".md") and path.is_file() and not any(
                    part in SKIPPED_PARTS or part.endswith(".egg-info") for part in path.parts):
                files.append(path)
    return files


def test_cited_markdown_files_exist():
    assert (REPO / "docs" / "design.md").is_file()
    problems = []
    for path in _scanned():
        for line, cited in broken_citations(path.read_text(encoding="utf-8"), path):
            problems.append(f"{path.relative_to(REPO)}:{line}: cites {cited}, which is not in the repository")
    assert not problems, "\n".join(problems)


def test_the_scan_covers_the_code_and_the_docs():
    names = {str(p.relative_to(REPO)) for p in _scanned()}
    for expected in ("README.md", "docs/design.md", "schemas/README.md", "deploy/README.md",
                     "service/slopemap/config/schema.py", "lab/slopemap_lab/__init__.py"):
        assert expected in names


def test_a_missing_file_is_caught_and_a_present_one_is_not():
    readme, design = REPO / "README.md", REPO / "docs" / "design.md"
    # bare names, against the repository root
    assert broken_citations('"""Zenoh keys (DESIGN.md section 3)."""', REPO / "service" / "x.py") == [
        (1, "DESIGN.md")]
    assert broken_citations("See docs/design.md, section Keys.", REPO / "service" / "x.py") == []
    assert broken_citations("See ``schemas/README.md``.\nand docs/nothing.md", readme) == [(2, "docs/nothing.md")]
    # Markdown links, against the citing file's folder
    assert broken_citations("[the design](docs/design.md#3-keys)", readme) == []
    assert broken_citations("[the design](design.md)", readme) == [(1, "design.md")]
    assert broken_citations("[wire](../schemas/README.md)", design) == []
    assert broken_citations("a\n[wire](schemas/README.md)", design) == [(2, "schemas/README.md")]
    assert broken_citations("[up](../../outside.md)", design) == [(1, "../../outside.md")]
    # URLs and other files are not citations of the repository's Markdown files
    assert broken_citations("https://github.com/o/r/blob/main/DESIGN.md and [x](https://e.org/A.md)"
                            " and [img](docs/view.png) and notes.mdx", readme) == []
