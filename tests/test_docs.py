"""Generated documentation is never stale: the settings reference is written from the settings'
one declaration (``make docs``), and this test fails when the committed file differs."""

from pathlib import Path

from evaluation.cli import settings_reference

ROOT = Path(__file__).resolve().parents[1]


def test_the_settings_reference_is_generated_from_the_declarations_and_current():
    from evaluation.config import EpisodeConfig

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
