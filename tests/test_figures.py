"""Every figure of the README and docs/ names the command that makes it, and that command still
makes it: ``stack.cli.figures`` holds the table, each picture's caption quotes its command, and
``make`` runs each one here into a scratch folder (the browser pictures in headless Chromium)."""

import re
import struct
from pathlib import Path

import pytest

from stack.cli.figures import BY_NAME, FIGURES, main, make

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
IMAGE = re.compile(r"!\[[^\]]*\]\((?:docs/)?img/([^)]+)\)")


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def shown() -> dict[str, tuple[Path, str]]:
    """figure name → (the page that shows it, the text after it)."""
    found = {}
    for page in PAGES:
        text = page.read_text()
        for m in IMAGE.finditer(text):
            found[m.group(1)] = (page, text[m.end():m.end() + 600])
    return found


def test_every_shown_figure_is_in_the_table_with_its_command_beside_it():
    figures = shown()
    assert set(figures) == set(BY_NAME), "pictures shown and the figures table differ"
    for name, (page, after) in figures.items():
        caption = after.strip().split("\n\n")[0]
        assert BY_NAME[name].command() in caption, f"{page.name}: {name} lacks its command"
        assert f"python scripts/figures.py {name}" in caption


def test_every_figure_in_the_table_is_in_docs_img():
    for f in FIGURES:
        assert (ROOT / "docs" / "img" / f.name).is_file(), f.name
    assert {p.name for p in (ROOT / "docs" / "img").glob("*.png")} == set(BY_NAME)


def test_an_unknown_figure_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["nope.png"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "unknown figure 'nope.png'" in err and "task_path.png" in err


@pytest.mark.parametrize("figure", FIGURES, ids=lambda f: f.name)
def test_the_named_command_makes_the_figure(figure, tmp_path):
    made = make(figure, tmp_path)
    width, height = png_size(made)
    assert made.stat().st_size > 10_000
    if figure.source in ("html", "interactive"):
        assert (width, height) == figure.size
    else:
        # a plot: the size the shipped picture has (the plots' fixed figure size and dpi)
        assert (width, height) == png_size(ROOT / "docs" / "img" / figure.name)
