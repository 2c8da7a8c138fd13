"""The README's table of filter settings is the settings' own declarations: every row, default, the rss_lab
preset's value and unit."""

from __future__ import annotations

from pathlib import Path

from localization.config import GROUPS, FilterConfig

README = Path(__file__).resolve().parent.parent / "README.md"


def _shown(value):
    """A default as the README writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(f"{v:g}" for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def settings_rows():
    """``{name: row}`` of the table the README must hold, from FilterConfig's declarations."""
    rows = {}
    defaults, lab = FilterConfig(), FilterConfig.preset("rss_lab")
    for name, f in FilterConfig.setting_fields().items():
        group = FilterConfig.group_of(name) or "filter"
        unit = f.metadata["unit"] or "-"
        default, lab_value = _shown(defaults.value(name)), _shown(lab.value(name))
        rows[name] = f"| `{name}` | {group} | {default} | {lab_value} | {unit} | {f.metadata['description']} |"
    return rows


def test_the_readme_lists_every_setting_with_its_default_and_unit():
    lines = README.read_text().splitlines()
    table = [line for line in lines if line.startswith("| `")]
    for name, row in settings_rows().items():
        assert row in lines, f"README.md: the settings table's row for {name} should read\n{row}"
    listed = {line.split("`")[1] for line in table if line.split("|")[2].strip() in ("filter", *GROUPS)}
    assert listed == set(settings_rows())
