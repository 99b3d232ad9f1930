"""What false detections cost the pilot: unintended state changes per minute per state.

A false detection is a command only if the interaction machine accepts it:
Down in Hovering lands, Circle in Teleoperated holds, Up in Autonomous takes
off, while the same Down in Autonomous, or Left with flips disabled, is
refused and changes nothing. "False positives per minute" counts both the
same; the pilot feels only the first kind. This module measures that:
**unintended state changes per minute, per state**.

* **False commands.** Every detection in a recording without gesture
  events (everyday motion, deliberate non-command motion), and in a gesture
  recording every detection that is not the event's correct prediction: an
  extra detection, or a first detection of the wrong class (a confusion).
  Labels map to machine gestures by the daemon's default map
  (:data:`wristlinkd.core.runner.DEFAULT_GESTURE_MAP`); an unmapped label is
  no command.
* **Judged in each resting state.** For each state the machine rests in
  (:data:`RESTING_STATES`: the flip states refuse every gesture while the
  flip runs), a real :class:`~wristlinkd.core.machine.Machine` is driven
  into it through its own table (a ready vehicle, Up, take-off confirmed, a
  flying vehicle, Circle, ...), and each recording's false commands are
  handed to it in order as :class:`~wristlinkd.core.events.GestureRecognised`
  at their watch time. One it refuses or ignores costs nothing and leaves
  the machine where it is; one it accepts (the state changes) is counted and
  the machine is driven back into the state: each false command is judged
  as if the pilot were in that state when it came.
* **Per minute** of the recordings streamed, per source (negative sources
  by name, gesture recordings as :data:`IN_GESTURE_RECORDINGS`), and per
  machine setting: flips as configured by default (disabled: Left and Right
  in Teleoperated are refused) and flips enabled at a safe height (every
  row of the table can fire).

Pure: streamed results in, counts out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from wristlinkd.core.errors import UsageError
from wristlinkd.core.events import (
    Event,
    GestureRecognised,
    TakeoffCompleted,
    TelemetryUpdated,
)
from wristlinkd.core.machine import Machine, MachineSettings
from wristlinkd.core.machine_types import Gesture, State
from wristlinkd.core.recogniser import Detection
from wristlinkd.core.runner import DEFAULT_GESTURE_MAP
from wristlinkd.core.telemetry import VehicleTelemetry
from wristlinkd.learning.scoring import CLASS_OF, StreamResult, assign_detections

__all__ = [
    "IN_GESTURE_RECORDINGS",
    "RESTING_STATES",
    "SETTINGS",
    "StateChanges",
    "false_commands",
    "machine_in",
    "unintended_state_changes",
]

#: The states the machine rests in (a flip state refuses every gesture).
RESTING_STATES: tuple[State, ...] = (
    State.AUTONOMOUS,
    State.HOVERING,
    State.TELEOPERATED,
    State.FLY_UP,
    State.FLY_DOWN,
)
#: The source under which gesture recordings' false commands are counted.
IN_GESTURE_RECORDINGS = "gesture-recordings"
_ON_GROUND = VehicleTelemetry(
    height_m=0.0, yaw_rad=0.0, link_ok=True, ready=True, ready_reason=""
)
_FLYING = VehicleTelemetry(
    height_m=10.0, yaw_rad=0.0, link_ok=True, ready=True, armed=True, airborne=True
)
_TAKE_OFF: tuple[Event, ...] = (
    GestureRecognised(Gesture.UP),
    TakeoffCompleted(2.5),
    TelemetryUpdated(_FLYING),
)
#: How each resting state is reached from the start, through the table.
_PATH: Mapping[State, tuple[Event, ...]] = {
    State.AUTONOMOUS: (),
    State.HOVERING: _TAKE_OFF,
    State.TELEOPERATED: (*_TAKE_OFF, GestureRecognised(Gesture.CIRCLE)),
    State.FLY_UP: (
        *_TAKE_OFF,
        GestureRecognised(Gesture.CIRCLE),
        GestureRecognised(Gesture.UP),
    ),
    State.FLY_DOWN: (
        *_TAKE_OFF,
        GestureRecognised(Gesture.CIRCLE),
        GestureRecognised(Gesture.DOWN),
    ),
}
#: The machine settings the figure is given for: the default (flips
#: disabled) and flips enabled with the vehicle above the flip height.
SETTINGS: Mapping[str, MachineSettings] = {
    "default": MachineSettings(),
    "flips_enabled": MachineSettings(flips_enabled=True),
}


def machine_in(state: State, settings: MachineSettings, now: float = 0.0) -> Machine:
    """Return a machine driven into ``state`` through its own table.

    Raises:
        UsageError: for a state that is not a resting state.
    """
    if state not in _PATH:
        raise UsageError(f"{state.value} is not a resting state")
    m = Machine(settings)
    m.handle(TelemetryUpdated(_ON_GROUND), now)
    for event in _PATH[state]:
        m.handle(event, now)
    if m.state is not state:  # pragma: no cover - the table changed
        raise UsageError(f"the path to {state.value} ends in {m.state.value}")
    return m


_GESTURE_OF: Mapping[str, Gesture] = dict(DEFAULT_GESTURE_MAP)


def false_commands(
    result: StreamResult, class_of: Mapping[str, str] = CLASS_OF
) -> tuple[Detection, ...]:
    """Return the detections of a recording the person did not intend, in order.

    Every detection of a negative recording; in a gesture recording every
    detection but the events' correct predictions (by class).
    """
    predicted, _ = assign_detections(result)
    intended = {
        id(p)
        for e, p in zip(result.events, predicted, strict=True)
        if p is not None and class_of.get(p.label, p.label) == class_of.get(e.label)
    }
    return tuple(d for d in result.detections if id(d) not in intended)


@dataclass(frozen=True)
class StateChanges:
    """Unintended state changes per source, setting and resting state.

    Attributes:
        counts: ``setting -> source -> state -> gesture -> count`` of false
            commands the machine accepted.
        commands: false commands per source (mapped to a gesture or not).
        minutes: minutes streamed per source.
    """

    counts: Mapping[str, Mapping[str, Mapping[State, Mapping[Gesture, int]]]]
    commands: Mapping[str, int]
    minutes: Mapping[str, float]

    def per_min(self, setting: str = "default") -> dict[str, dict[State, float]]:
        """Return, per source and resting state, accepted false commands per minute.

        Raises:
            KeyError: for a setting not measured.
        """
        out = {}
        for source, by_state in self.counts[setting].items():
            m = self.minutes[source]
            out[source] = {
                s: sum(by_state[s].values()) / m if m > 0 else 0.0
                for s in RESTING_STATES
            }
        return out

    def to_json(self) -> dict[str, object]:
        """Return the figures as a JSON-ready object (``evaluate --json``)."""
        return {
            "definition": "false commands (every detection of a negative "
            "recording; extra and wrong-class detections of a gesture "
            "recording) handed to the real interaction machine resting in each "
            "state; per minute, the ones it accepted (the state changed)",
            "minutes": {k: round(v, 2) for k, v in sorted(self.minutes.items())},
            "false_commands": dict(sorted(self.commands.items())),
            **{
                f"per_min_{setting}": {
                    source: {s.value: round(v, 3) for s, v in rates.items()}
                    for source, rates in sorted(self.per_min(setting).items())
                }
                for setting in self.counts
            },
            "counts_flips_enabled": {
                source: {
                    s.value: {g.value: n for g, n in by_g.items() if n}
                    for s, by_g in by_state.items()
                }
                for source, by_state in sorted(self.counts["flips_enabled"].items())
            },
        }

    def render(self) -> str:
        """Return the per-state rates as a plain-text table."""
        rows = [
            (f"{source} ({setting.replace('_', ' ')})", rates)
            for setting in self.counts
            for source, rates in sorted(self.per_min(setting).items())
        ]
        head = "unintended state changes / min"
        width = max(len(head), *(len(name) for name, _ in rows)) + 2
        lines = [f"{head:<{width}}" + "".join(f"{s.value:>13}" for s in RESTING_STATES)]
        lines += [
            f"{name:<{width}}" + "".join(f"{rates[s]:>13.3f}" for s in RESTING_STATES)
            for name, rates in rows
        ]
        return "\n".join(lines)


def unintended_state_changes(
    results: Sequence[StreamResult],
    class_of: Mapping[str, str] = CLASS_OF,
    settings: Mapping[str, MachineSettings] = SETTINGS,
) -> StateChanges:
    """Hand every recording's false commands to the machine in each resting state.

    Args:
        results: streamed recordings (:func:`wristlinkd.learning.scoring.stream`).
        class_of: label -> class, to tell a correct prediction.
        settings: name -> machine settings to measure with (by default: the
            default settings and flips enabled).
    """
    minutes: dict[str, float] = {}
    commands: dict[str, int] = {}
    fed: list[tuple[str, tuple[tuple[float, Gesture, Detection], ...]]] = []
    for r in results:
        source = r.source if not r.events else IN_GESTURE_RECORDINGS
        minutes[source] = minutes.get(source, 0.0) + r.duration_s / 60.0
        wrong = false_commands(r, class_of)
        commands[source] = commands.get(source, 0) + len(wrong)
        mapped = tuple(
            (d.watch_time_ms / 1000.0, _GESTURE_OF[d.label], d)
            for d in wrong
            if d.label in _GESTURE_OF
        )
        fed.append((source, mapped))
    counts: dict[str, dict[str, dict[State, dict[Gesture, int]]]] = {}
    for name, machine_settings in settings.items():
        by_source: dict[str, dict[State, dict[Gesture, int]]] = {
            source: {s: dict.fromkeys(Gesture, 0) for s in RESTING_STATES}
            for source in minutes
        }
        for state in RESTING_STATES:
            for source, mapped in fed:
                m = machine_in(state, machine_settings)
                for now, gesture, d in mapped:
                    m.handle(GestureRecognised(gesture, d.label, d.score), now)
                    if m.state is not state:
                        by_source[source][state][gesture] += 1
                        m = machine_in(state, machine_settings, now)
        counts[name] = by_source
    return StateChanges(counts, commands, minutes)
