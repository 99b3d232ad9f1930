"""Draw a flight: the path from above, altitude against the envelope, haptics."""

from __future__ import annotations

from pathlib import Path

from wristlinkd.scenario.story import Sample, StoryResult

__all__ = ["plot_flight"]


def plot_flight(result: StoryResult, path: Path, title: str) -> None:
    """Write a PNG of the flight (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    track = result.track
    t = [s.t_s for s in track]
    fig = plt.figure(figsize=(12, 8), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.6))
    top = fig.add_subplot(grid[:, 0])
    alt = fig.add_subplot(grid[0:2, 1])
    hap = fig.add_subplot(grid[2, 1], sharex=alt)

    top.plot([s.east_m for s in track], [s.north_m for s in track], color="tab:blue")
    if track:
        top.plot(track[0].east_m, track[0].north_m, "go", label="start")
        top.plot(track[-1].east_m, track[-1].north_m, "rs", label="end")
        # Where each gesture was recognised, on the path.
        for i, (when, gesture) in enumerate(result.gestures):
            at = _nearest(track, when)
            top.plot(
                at.east_m, at.north_m, "kD", ms=4, label="gesture" if i == 0 else None
            )
            top.annotate(
                gesture,
                (at.east_m, at.north_m),
                xytext=(4, 4 + 9 * (i % 2)),
                textcoords="offset points",
                fontsize=8,
                color="dimgrey",
            )
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    top.set_title("path seen from above")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(alpha=0.3)
    top.legend(loc="best")

    alt.plot(t, [s.height_m for s in track], color="tab:blue", label="height")
    alt.axhline(result.max_height_m, color="tab:red", ls="--", label="hM")
    alt.axhline(result.min_height_m, color="tab:orange", ls="--", label="hm")
    for when, gesture in result.gestures:
        alt.axvline(when, color="grey", alpha=0.4)
        alt.annotate(
            gesture,
            (when, result.max_height_m),
            rotation=90,
            va="top",
            ha="right",
            fontsize=8,
            color="dimgrey",
        )
    alt.set_ylabel("height above home (m)")
    alt.set_title(title)
    alt.grid(alpha=0.3)
    # Outside the axes: the gesture labels run along the top of the plot.
    alt.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))

    hap.plot(
        t,
        [s.haptic_level for s in track],
        color="tab:purple",
        drawstyle="steps-post",
        label="cue level",
    )
    acks = [when for when, h in result.haptics if h.kind == "ack"]
    if acks:
        hap.plot(
            acks, [1.0] * len(acks), "v", color="tab:green", label="acknowledgement"
        )
    hap.set_ylim(-0.05, 1.12)
    hap.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    hap.set_xlabel("time (s)")
    hap.set_ylabel("haptic level")
    hap.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _nearest(track: list[Sample], t_s: float) -> Sample:
    """Return the track's sample closest in time to ``t_s``."""
    return min(track, key=lambda s: abs(s.t_s - t_s))
