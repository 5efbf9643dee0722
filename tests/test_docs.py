"""The README leads and docs/ explains: the README stays short, every link from it into docs/
resolves (the page, and the heading an anchor names), every page of docs/ is linked from it, and
the pages' own links resolve too. Images are files that exist."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
MAX_README_LINES = 250


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, flags=re.M)}


def links(page: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return [m.group(1) for m in LINK.finditer(text)]


def local_targets(page: Path):
    """(link, file it names, anchor or None) for every link that is not to the web."""
    for link in links(page):
        if re.match(r"[a-z]+://|mailto:", link):
            continue
        path, _, anchor = link.partition("#")
        target = (page.parent / path).resolve() if path else page.resolve()
        yield link, target, anchor or None


PAGES = sorted(DOCS.glob("*.md"))


def test_readme_is_short_and_starts_with_the_two_commands():
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_README_LINES
    block = README.read_text().split("```bash\n", 1)[1].split("```", 1)[0].splitlines()
    assert block == [
        "python -m pip install -e . && python scripts/track.py --space task",
        'python -m pip install -e ".[test]" && python -m pytest -q',
    ]


def test_ci_runs_the_readme_test_command():
    assert 'python -m pip install -e ".[test]" && python -m pytest -q' in (
        ROOT / ".ci" / "run"
    ).read_text()


@pytest.mark.parametrize("page", [README, *PAGES], ids=lambda p: p.name)
def test_every_local_link_resolves(page):
    broken = []
    for link, target, anchor in local_targets(page):
        if not target.exists():
            broken.append(f"{link}: no such file")
        elif anchor and target.suffix == ".md" and anchor not in anchors(target):
            broken.append(f"{link}: no heading '{anchor}' in {target.name}")
    assert not broken, broken


def test_every_docs_page_is_linked_from_the_readme():
    linked = {t for _, t, _ in local_targets(README) if t.parent == DOCS.resolve()}
    assert PAGES, "docs/ has no pages"
    missing = [p.name for p in PAGES if p.resolve() not in linked]
    assert not missing, f"pages the README does not link: {missing}"


def test_the_slug_rule():
    assert slug("Limits as constraints (QP laws)") == "limits-as-constraints-qp-laws"
    assert slug("In the browser (Meshcat)") == "in-the-browser-meshcat"
    assert slug("`--space task`: the arm") == "--space-task-the-arm"
