"""The README is the front door: short, and every link in it leads somewhere. The site's links are checked by
`mkdocs build --strict` in bin/test, with the site's anchors; the README is not part of the site, and the pages
are also read as they are (on GitHub, whose anchors are made a little differently), so both are checked here."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"

# Issue 12: what a newcomer reads first fits in one sitting; the rest is in docs/.
MAX_LINES = 250

_LINK = re.compile(r"\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def anchor(heading: str) -> str:
    """A heading's anchor as GitHub makes it (where the README is read): lower case, punctuation dropped,
    each space a hyphen."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    """The anchors of every heading outside code blocks."""
    text = _FENCE.sub("", markdown)
    return {anchor(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}


def broken_links(path: Path) -> list[str]:
    """Relative links of a Markdown file whose file or heading does not exist (web links are not followed)."""
    broken = []
    for target in _LINK.findall(_FENCE.sub("", path.read_text(encoding="utf-8"))):
        if re.match(r"[a-z]+:", target):
            continue
        file_part, _, fragment = target.partition("#")
        file = (path.parent / file_part) if file_part else path
        check_anchor = file.exists() and fragment and file.suffix == ".md"
        if not file.exists() or (check_anchor and fragment not in anchors(file.read_text(encoding="utf-8"))):
            broken.append(target)
    return broken


def test_the_readme_is_short() -> None:
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines < MAX_LINES, f"README.md has {lines} lines: move the detail to a page of docs/"


def test_every_link_in_the_readme_leads_somewhere() -> None:
    assert broken_links(README) == []


def test_every_link_between_the_pages_leads_somewhere_when_read_as_markdown() -> None:
    pages = sorted((ROOT / "docs").rglob("*.md"))
    assert len(pages) > 10
    assert {page.relative_to(ROOT).as_posix(): broken_links(page) for page in pages if broken_links(page)} == {}


def test_a_broken_link_is_found(tmp_path: Path) -> None:
    (tmp_path / "page.md").write_text("# A page\n\n## Its part (`code`)\n", encoding="utf-8")
    doc = tmp_path / "doc.md"
    doc.write_text(
        "[ok](page.md) [ok](page.md#its-part-code) [ok](#here) [web](https://example.org/x)\n"
        "# Here\n"
        "[gone](nowhere.md) [no anchor](page.md#elsewhere)\n"
        "```\n[in code](ignored.md)\n```\n",
        encoding="utf-8",
    )
    assert broken_links(doc) == ["nowhere.md", "page.md#elsewhere"]
