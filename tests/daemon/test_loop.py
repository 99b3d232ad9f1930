"""The control loop on a real event loop: when ticks and cues go out."""

from __future__ import annotations

import asyncio

from tests.support.runner import ScriptedRecogniser
from wristlinkd.core.effects import PushState, SetpointFlu, VehicleCommand
from wristlinkd.core.haptics import HapticCue
from wristlinkd.core.inbox import Inbox
from wristlinkd.core.runner import Runner, RunnerSettings
from wristlinkd.core.signals import Euler, ImuSample, SignalFrame
from wristlinkd.daemon.loop import ControlLoop


class _Fuser:
    def update(self, sample: ImuSample) -> SignalFrame:
        return SignalFrame(
            sample.watch_time_ms, Euler(0.0, 0.0, 0.0), sample.acc_m_s2, (0.0,) * 3
        )

    def reset(self) -> None:
        pass


class _Ports:
    """Both ports; a cue is 'written' by a callback, as a writer task would."""

    def __init__(self) -> None:
        self.order: list[str] = []

    def stream(self, setpoint: SetpointFlu) -> None:
        self.order.append("setpoint")

    def command(self, command: VehicleCommand) -> None:
        self.order.append(type(command).__name__)

    def send_haptic(self, cue: HapticCue) -> None:
        asyncio.get_running_loop().call_soon(self.order.append, f"cue {cue.kind}")

    def send_state(self, state: PushState) -> None:
        pass


async def test_a_cue_goes_out_before_the_tick_of_its_sample() -> None:
    """A sample that completes a gesture and makes a tick due: the cue's
    writer runs first, the setpoint right after it, on the next turn of the
    event loop."""
    loop = asyncio.get_running_loop()
    recogniser = ScriptedRecogniser()
    ports = _Ports()
    inbox = Inbox()
    control = ControlLoop(
        Runner(RunnerSettings(), recogniser), _Fuser(), inbox, ports, ports, loop.time
    )
    stop = asyncio.Event()
    task = asyncio.create_task(control.run(stop))
    try:
        # 40 Hz, below the 50 Hz maximum: a tick falls on every sample.
        for k in range(12):
            if k == 10:
                recogniser.next_label = "up"  # acked: a cue
            ports.order.append(f"sample {k}")
            inbox.put_sample("w", ImuSample(25.0 * k, (0.0, 0.0, 9.8)), loop.time())
            await asyncio.sleep(0.025)
    finally:
        stop.set()
        await task
    before = ports.order[: ports.order.index("sample 10")]
    assert before.count("setpoint") >= 10  # one on each sample (or more)
    after = ports.order[ports.order.index("sample 10") :]
    assert after[:3] == ["sample 10", "cue ack", "setpoint"], ports.order
