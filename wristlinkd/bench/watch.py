"""``wristlinkd bench watch``: decode cost per sample (JSON, binary) and fusion cost.

Every figure is measured in this run; the ratios compare against the
binary single-sample decode of the same run, never a fixed time.

Warm and cold. The warm figures call each piece back to back, as a loop
does. The daemon does not: a watch sends one message per 100 Hz sample and
the daemon sleeps in between, so every call meets caches (and, on a virtual
machine, a host core) that other work has had meanwhile. The ``cold_``
figures sleep ``--cold-gap-ms`` before each of ``--cold-calls`` calls and
report the median CPU time of one call (``time.thread_time``): the
hot path's JSON decoder (``decode_samples_json``), ``decode_packet`` (its
reference, pydantic), and fusion. ``cold_over_warm`` says how much dearer
the same code is when it runs that way.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TypeVar

from wristlinkd.core.fusion import WatchFusion
from wristlinkd.core.protocol import decode_packet, encode_binary_imu
from wristlinkd.core.sample_decoder import decode_samples_json
from wristlinkd.core.signals import ImuSample

T = TypeVar("T")

HELP = "decode cost per sample (JSON, binary) and fusion cost per sample"

KEY = b"bench-pairing-token"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this suite's arguments."""
    parser.add_argument("--samples", type=int, default=20000, help="samples per case")
    parser.add_argument("--batch", type=int, default=32, help="samples per batch")
    parser.add_argument(
        "--cold-calls", type=int, default=300, help="calls per cold figure"
    )
    parser.add_argument(
        "--cold-gap-ms",
        type=float,
        default=10.0,
        help="sleep before each cold call (a 100 Hz watch's period)",
    )


def _samples(n: int) -> list[ImuSample]:
    """Generated motion: a slow roll with noise-free gyro (no dataset involved)."""
    out = []
    for i in range(n):
        t = i * 0.02
        a = 0.5 * math.sin(t)
        out.append(
            ImuSample(
                t * 1000.0,
                (0.1, 9.80665 * math.sin(a), 9.80665 * math.cos(a)),
                (0.5 * math.cos(t), 0.01, -0.02),
            )
        )
    return out


def _per_sample_us(fn: Callable[[], object], repeats: int, per_call: int) -> float:
    """Return the cost per sample of the fastest of five rounds (a shared
    machine adds noise, never speed)."""
    rounds = 5
    per_round = max(1, repeats // rounds)
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(per_round):
            fn()
        best = min(best, time.perf_counter() - start)
    return best / (per_round * per_call) * 1e6


def _cold_us(fn: Callable[[T], object], items: Sequence[T], gap_s: float) -> float:
    """Return the median CPU time of one call made after a sleep of ``gap_s``."""
    times = []
    for item in items:
        time.sleep(gap_s)
        start = time.thread_time()
        fn(item)
        times.append(time.thread_time() - start)
    return statistics.median(times) * 1e6


def _json(sample: ImuSample, seq: int) -> bytes:
    return json.dumps(
        {
            "type": "imu",
            "seq": seq,
            "t_ms": sample.watch_time_ms,
            "acc": list(sample.acc_m_s2),
            "gyro": list(sample.gyro_rad_s or ()),
        }
    ).encode()


def run(args: argparse.Namespace) -> Mapping[str, object]:
    """Measure; return the figures (microseconds per sample and ratios)."""
    n, b = max(100, args.samples), max(2, min(255, args.batch))
    samples = _samples(b)
    one_json = _json(samples[0], 1)
    batch_json = json.dumps(
        {
            "type": "batch",
            "seq": 1,
            "samples": [
                {
                    "t_ms": s.watch_time_ms,
                    "acc": list(s.acc_m_s2),
                    "gyro": list(s.gyro_rad_s or ()),
                }
                for s in samples
            ],
        }
    ).encode()
    one_bin = encode_binary_imu(samples[:1], seq=1)
    batch_bin = encode_binary_imu(samples, seq=1)
    batch_udp = encode_binary_imu(samples, seq=1, session=7, key=KEY)
    us = {
        "decode_json_us": _per_sample_us(lambda: decode_packet(one_json), n, 1),
        "decode_json_fast_us": _per_sample_us(
            lambda: decode_samples_json(one_json), n, 1
        ),
        "decode_json_batch_us": _per_sample_us(
            lambda: decode_packet(batch_json), n // b, b
        ),
        "decode_binary_us": _per_sample_us(
            lambda: decode_packet(one_bin, binary=True), n, 1
        ),
        "decode_binary_batch_us": _per_sample_us(
            lambda: decode_packet(batch_bin, binary=True), n // b, b
        ),
        "decode_udp_batch_us": _per_sample_us(
            lambda: decode_packet(batch_udp, key=KEY), n // b, b
        ),
    }
    stream = _samples(n)
    variants: dict[str, Callable[[ImuSample], ImuSample]] = {
        "fusion_imufusion_us": lambda s: s,
        "fusion_quaternion_us": lambda s: ImuSample(
            s.watch_time_ms, s.acc_m_s2, s.gyro_rad_s, quat_wxyz=(1.0, 0.0, 0.0, 0.0)
        ),
        "fusion_tilt_us": lambda s: ImuSample(s.watch_time_ms, s.acc_m_s2),
    }
    for name, make in variants.items():
        it = iter([make(s) for s in stream] * 2)  # enough for the five rounds
        fusion = WatchFusion()
        us[name] = _per_sample_us(
            lambda f=fusion, i=it: f.update(next(i)),  # type: ignore[misc]
            n,
            1,
        )
    cold_n, gap_s = max(10, args.cold_calls), max(0.0, args.cold_gap_ms) / 1000.0
    messages = [_json(sample, seq) for seq, sample in enumerate(stream[:cold_n], 1)]
    cold_fusion = WatchFusion()
    cold = {
        "cold_decode_json_fast_us": _cold_us(decode_samples_json, messages, gap_s),
        "cold_decode_json_us": _cold_us(decode_packet, messages, gap_s),
        "cold_fusion_imufusion_us": _cold_us(
            cold_fusion.update, stream[:cold_n], gap_s
        ),
    }
    base = us["decode_binary_us"]
    return {
        **cold,
        "cold_gap_ms": gap_s * 1000.0,
        "cold_calls": cold_n,
        "cold_over_warm_decode_json_fast": cold["cold_decode_json_fast_us"]
        / us["decode_json_fast_us"],
        "cold_over_warm_fusion": cold["cold_fusion_imufusion_us"]
        / us["fusion_imufusion_us"],
        **us,
        "batch": b,
        "json_bytes_per_sample": len(one_json),
        "binary_bytes_per_sample": len(one_bin),
        "ratio_json_to_binary": us["decode_json_us"] / base,
        "ratio_json_batch_to_binary_batch": us["decode_json_batch_us"]
        / us["decode_binary_batch_us"],
        "ratio_fusion_to_binary_decode": us["fusion_imufusion_us"] / base,
    }


def render(figures: Mapping[str, object]) -> str:
    """Return the figures as a short table."""
    f = figures
    rows = [
        ("decode JSON imu", f["decode_json_us"]),
        ("decode JSON imu, hot path's decoder", f["decode_json_fast_us"]),
        (f"decode JSON batch of {f['batch']}", f["decode_json_batch_us"]),
        ("decode binary imu", f["decode_binary_us"]),
        (f"decode binary batch of {f['batch']}", f["decode_binary_batch_us"]),
        (f"decode UDP (HMAC) batch of {f['batch']}", f["decode_udp_batch_us"]),
        ("fusion, imufusion (gyro + acc)", f["fusion_imufusion_us"]),
        ("fusion, watch quaternion", f["fusion_quaternion_us"]),
        ("fusion, tilt only (acc)", f["fusion_tilt_us"]),
    ]
    lines = ["watch link: cost per sample (this run)"]
    lines += [f"  {name:<36} {float(str(value)):8.2f} us" for name, value in rows]
    lines.append(
        f"  JSON / binary: {f['ratio_json_to_binary']:.1f}x single, "
        f"{f['ratio_json_batch_to_binary_batch']:.1f}x batched; "
        f"fusion / binary decode: {f['ratio_fusion_to_binary_decode']:.1f}x"
    )
    lines.append(
        f"  bytes per single sample: JSON {f['json_bytes_per_sample']}, "
        f"binary {f['binary_bytes_per_sample']}"
    )
    lines.append(
        f"  cold (each call {f['cold_gap_ms']:g} ms after the last, median of "
        f"{f['cold_calls']}): hot path's JSON decoder "
        f"{f['cold_decode_json_fast_us']:.1f} us "
        f"(x{f['cold_over_warm_decode_json_fast']:.1f} warm), decode_packet "
        f"{f['cold_decode_json_us']:.1f} us, fusion "
        f"{f['cold_fusion_imufusion_us']:.1f} us "
        f"(x{f['cold_over_warm_fusion']:.1f} warm)"
    )
    return "\n".join(lines)
