"""Laws whatever happens: an operation ends once; without a link nothing succeeds."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings, strategies as st

from wristlinkd.core.effects import Flip, Land, Takeoff
from wristlinkd.core.events import (
    CommandRejected,
    FlipCompleted,
    FlipFailed,
    LandingCompleted,
    LandingFailed,
    TakeoffCompleted,
    TakeoffFailed,
    VehicleEvent,
)
from wristlinkd.core.machine_types import FlipDirection
from wristlinkd.operations.commands import LinkCommand
from wristlinkd.operations.modes import Autopilot

from .rig import Rig

ENDS = (
    TakeoffCompleted,
    TakeoffFailed,
    LandingCompleted,
    LandingFailed,
    FlipCompleted,
    FlipFailed,
)
COMMANDS: list[LinkCommand] = [
    Takeoff(2.0),
    Takeoff(8.0),
    Land(),
    Flip(FlipDirection.LEFT),
    Flip(FlipDirection.RIGHT),
]
NAMES = ["arm", "takeoff", "set mode GUIDED", "set mode OFFBOARD", "set mode LAND"]

actions = st.lists(
    st.one_of(
        st.tuples(st.just("request"), st.sampled_from(COMMANDS)),
        st.tuples(st.just("run"), st.floats(0.05, 4.0)),
        st.tuples(st.just("silent"), st.booleans()),
        st.tuples(st.just("stream"), st.booleans()),
        st.tuples(st.just("refuse"), st.sampled_from(NAMES)),
        st.tuples(st.just("unanswered"), st.sampled_from(NAMES)),
        st.tuples(st.just("disarm"), st.none()),
        st.tuples(st.just("mode"), st.sampled_from([0, 2, 4, 9, 14, 393216])),
    ),
    max_size=25,
)


def ends(events: list[VehicleEvent]) -> int:
    return sum(
        isinstance(e, ENDS)
        or (isinstance(e, CommandRejected) and e.command != "setpoint")
        for e in events
    )


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    autopilot=st.sampled_from(list(Autopilot)),
    script=actions,
    flips=st.booleans(),
)
def test_every_operation_ends_exactly_once_and_none_succeeds_without_a_link(
    autopilot: Autopilot,
    script: list[tuple[str, object]],
    flips: bool,
) -> None:
    rig = Rig(autopilot, config={"flips_enabled": flips, "takeoff_timeout_s": 10.0})
    rig.streaming = True
    rig.connect()
    superseded = 0
    for kind, value in script:
        if kind == "request":
            started = [n for n in rig.notes if n.startswith("vehicle command: ")]
            if rig.ops.busy and not started[-1].startswith("vehicle command: flip"):
                superseded += 1
            rig.request(value)  # type: ignore[arg-type]
        elif kind == "run":
            for _ in range(int(float(value) / 0.05) + 1):  # type: ignore[arg-type]
                was_up = rig.ops.link_ok
                n = len(rig.events)
                rig.run(0.05)
                if not was_up and not rig.ops.link_ok:
                    new = rig.events[n:]
                    assert not any(
                        isinstance(e, (TakeoffCompleted, FlipCompleted)) for e in new
                    ), "success reported while the link was down"
        elif kind == "silent":
            rig.silent = bool(value)
        elif kind == "stream":
            rig.streaming = bool(value)
        elif kind == "refuse":
            rig.refuse[str(value)] = f"{value}: denied"
        elif kind == "unanswered":
            rig.unanswered.add(str(value))
        elif kind == "disarm":
            rig.armed = False
            rig.height_m = 0.0
        else:
            rig.mode = int(value)  # type: ignore[call-overload]
        starts = sum(n.startswith("vehicle command: ") for n in rig.notes)
        assert ends(rig.events) + superseded <= starts  # nothing ends twice
    running = 1 if rig.ops.busy else 0
    rig.take(rig.ops.close())
    starts = sum(n.startswith("vehicle command: ") for n in rig.notes)
    assert ends(rig.events) + superseded + running == starts
    assert not rig.ops.busy
