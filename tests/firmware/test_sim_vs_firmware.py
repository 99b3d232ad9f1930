"""The built-in simulator measured against the firmware, figure by figure.

One scripted sequence (``flight.py``) flew on ``wristlinkd sim`` and on the
real firmware in the same session (``conftest.recordings``); every figure
with a tolerance must agree within it, the firmware being the reference.
With ``WRISTLINKD_RECORD_FIRMWARE=1`` the figures of this run become
``docs/firmware-figures.json`` and the README's table (``table.py``).
"""

from __future__ import annotations

import os

import pytest

from tests.firmware import table
from tests.firmware.conftest import flown
from tests.firmware.figures import FIGURES, Figure, figures
from tests.firmware.flight import Recording

pytestmark = [pytest.mark.firmware, pytest.mark.slow, pytest.mark.timeout(420)]

COMPARED = [
    (autopilot, f)
    for autopilot in ("ardupilot", "px4")
    for f in FIGURES
    if f.compared_on(autopilot)
]


@pytest.mark.parametrize(
    ("autopilot", "figure"), COMPARED, ids=[f"{a}-{f.key}" for a, f in COMPARED]
)
def test_the_simulator_matches_the_firmware(
    recordings: dict[str, Recording], autopilot: str, figure: Figure
) -> None:
    """The simulator's figure is within its tolerance of the firmware's."""
    sim = figures(flown(recordings[f"mavlink-{autopilot}-sim"]))[figure.key]
    fw = figures(flown(recordings[f"mavlink-{autopilot}-firmware"]))[figure.key]
    assert figure.tolerance is not None
    if fw is None:
        assert sim is None, f"{figure.label}: the firmware has none, the sim {sim}"
        return
    assert sim is not None, f"{figure.label}: the firmware {fw:.2f}, the sim none"
    assert abs(sim - fw) <= figure.tolerance, (
        f"{figure.label}: sim {sim:.2f} vs firmware {fw:.2f} {figure.unit} "
        f"(tolerance {figure.tolerance})"
    )


def test_record_the_table(recordings: dict[str, Recording]) -> None:
    """Write this run's figures and the README's table when asked to."""
    if os.environ.get(table.RECORD_ENV) != "1":
        pytest.skip(f"set {table.RECORD_ENV}=1 to record the README's table")
    values = {target: figures(flown(recordings[target])) for target, _ in table.COLUMNS}
    table.record("sequence", values)
    text = table.README.read_text()
    assert table.readme_block(text, "sim-vs-firmware") == table.render_sequence(
        table.load()
    )
