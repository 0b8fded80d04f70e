"""Generated documentation is never stale: the settings reference is written from the settings'
one declaration (``make docs``), and this test fails when the committed file differs."""

from pathlib import Path

from evaluation.cli import settings_reference

ROOT = Path(__file__).resolve().parents[1]


def test_the_settings_reference_is_generated_from_the_declarations_and_current():
    from evaluation.core.config import EpisodeConfig

    text = (ROOT / "docs" / "settings.md").read_text()
    assert text == settings_reference(), "docs/settings.md is stale: run `make docs`"
    for parameter, flag in EpisodeConfig.settings():  # every declared setting, with its bounds
        assert f"`{parameter.name}`" in text and parameter.allowed() in text
        if flag is not None:
            assert f"| {flag} |" in text
    for team_flag in ("--rovers", "--starts", "--budget-sharing", "--team-fantasies"):
        assert f"| {team_flag} |" in text


def test_the_readme_points_to_the_settings_reference_instead_of_listing_them():
    readme = (ROOT / "README.md").read_text()
    assert "docs/settings.md" in readme


# The README is a front door: short, starting with the two set-up commands, linking every page
# of docs/, and no relative link in it or in docs/ points nowhere.

import re

README_MAX_LINES = 260
_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.M | re.S)
_INLINE_CODE = re.compile(r"`[^`\n]*`")


def markdown_links(text):
    """The targets of the markdown links and images in ``text``, outside code."""
    text = _INLINE_CODE.sub("", _FENCE.sub("", text))
    return _LINK.findall(text)


def broken_links(path):
    """The relative links of the markdown file ``path`` whose file does not exist."""
    broken = []
    for target in markdown_links(path.read_text()):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # http(s), mailto; an anchor on the page itself
        file = target.split("#", 1)[0].split("?", 1)[0]
        if not (path.parent / file).exists():
            broken.append(target)
    return broken


def unlinked_pages(readme, docs):
    """The .md pages of ``docs`` that the markdown file ``readme`` does not link to directly."""
    linked = {(readme.parent / target.split("#", 1)[0]).resolve() for target in markdown_links(readme.read_text())}
    return sorted(page.name for page in docs.glob("*.md") if page.resolve() not in linked)


def setup_commands(readme_text):
    """The commands of the README's first code block, which must come right after its title."""
    lines = readme_text.split("\n")
    body = [line for line in lines if line.strip()]
    assert body[0].startswith("# "), "the README starts with its title"
    assert body[1].startswith("```"), "the README's first content is the set-up commands' code block"
    start = lines.index(body[1]) + 1
    end = lines.index("```", start)
    return [line.split("#", 1)[0].strip() for line in lines[start:end] if line.split("#", 1)[0].strip()]


def ci_commands(script_text):
    """The commands .ci/run runs, without its comments and shell preamble (set, cd)."""
    commands = []
    for line in script_text.split("\n"):
        line = line.split("#", 1)[0].strip()
        if line and not re.match(r"(set|cd)\b", line):
            commands.append(line)
    return commands


def test_the_readme_is_a_front_door_of_at_most_260_lines():
    lines = (ROOT / "README.md").read_text().count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines: move detail into docs/"


def test_every_docs_page_is_linked_from_the_readme():
    docs = ROOT / "docs"
    assert len(list(docs.glob("*.md"))) >= 10
    assert unlinked_pages(ROOT / "README.md", docs) == []


def test_every_relative_link_of_the_readme_and_the_docs_points_to_a_file():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    assert sum(len(markdown_links(page.read_text())) for page in pages) > 30
    assert {page.name: broken_links(page) for page in pages if broken_links(page)} == {}


def test_the_readme_starts_with_the_two_setup_commands_and_ci_runs_its_test_command():
    demo, test = setup_commands((ROOT / "README.md").read_text())
    assert (demo, test) == ("make demo", "make test")
    makefile = (ROOT / "Makefile").read_text()
    for command in (demo, test):
        assert re.search(rf"^{command.split()[1]}:", makefile, re.M), f"no Makefile target for `{command}`"
    assert ci_commands((ROOT / ".ci" / "run").read_text()) == [test], ".ci/run runs exactly the README's test command"


def test_the_checks_themselves_catch_what_they_look_for(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "there.md").write_text("")
    page.write_text("[a](there.md) [b](there.md#x) ![c](gone.png) [d](https://x.org/y) [e](#top) "
                    "`[f](inline.md)`\n```\n[g](fenced.md)\n```\n[h](gone/page.md#x)\n")
    assert broken_links(page) == ["gone.png", "gone/page.md#x"]
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "a.md").write_text("")
    (docs / "b.md").write_text("")
    readme = tmp_path / "README.md"
    readme.write_text("[a](docs/a.md#x) `[b](docs/b.md)`\n")
    assert unlinked_pages(readme, docs) == ["b.md"]
    readme.write_text("[a](docs/a.md#x) and [b](./docs/b.md)\n")
    assert unlinked_pages(readme, docs) == []
    assert setup_commands("# t\n\n```bash\nmake demo   # x\nmake test\n```\nmore\n") == ["make demo", "make test"]
    assert ci_commands("#!/usr/bin/env bash\n# c\nset -euo pipefail\ncd x\nmake test\n") == ["make test"]
    assert ci_commands("set -e\nmake test -k fast\n") == ["make test -k fast"]
