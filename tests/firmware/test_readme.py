"""The README's firmware figures are the recorded ones (no firmware needed)."""

from __future__ import annotations

import pytest

from tests.firmware import table


@pytest.mark.parametrize("name", sorted(table.BLOCKS))
def test_the_readme_tables_are_the_recorded_figures(name: str) -> None:
    """Each README block equals its part of docs/firmware-figures.json, rendered."""
    part, render = table.BLOCKS[name]
    data = table.load()
    assert part in data
    assert table.readme_block(table.README.read_text(), name) == render(data)


def test_every_target_was_recorded() -> None:
    """The sequence part has every column's target."""
    data = table.load()
    assert set(data["sequence"]) == {target for target, _ in table.COLUMNS}
