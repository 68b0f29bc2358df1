"""CAN timing tests of services/nodes/bus.py: the bus proxy as a node, driven by stubs.

A tiny harness hosts the :class:`CanBusNode` in the :class:`InProcessRuntime`
between stub senders (each hands its scheduled frames to ``tx_<name>`` at
the scheduled times) and stub receivers (record every frame and when it
arrived). Expected times are worked out here from the bit timing of the
CAN specification, with a reference bit builder, CRC-15 and stuffer of
this file's own (written bit by bit from the specification, not shared
with ``protocol/``), so a wrong count in the bus or the protocol package
fails here.

Timeline of the model (module docstring of services/nodes/bus.py): a frame that
finds the bus idle at ``t`` starts (SOF) at ``t + 1 bit``; it is delivered
at ``start + (bits - 3) bit`` (end of EOF) and the bus is free for the next
SOF at ``start + bits bit`` (after the 3-bit interframe space).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jitterloop.protocol.arbitration import arbitration_key
from jitterloop.protocol.bit_timing import (
    INTERFRAME_BITS,
    VALID_BITRATES,
    BitTiming,
    error_frame_bits,
    error_recovery_duration,
    frame_bit_length,
    worst_case_bits,
)
from jitterloop.protocol.codec import ACTUATION_IDS, BACKGROUND_IDS, Codec
from jitterloop.protocol.frame import CanFrame
from jitterloop.protocol.stuffing import unstuffed_length
from jitterloop.services.nodes.bus import BackgroundSource, BusConfig, CanBusNode
from jitterloop.services.runtime.inproc import InProcessRuntime
from jitterloop.services.nodes.messages import BusFrame
from jitterloop.services.nodes.node import Send, Step
from jitterloop.services.loop.wiring import Wiring

CODEC = Codec()
M2_ID = ACTUATION_IDS["l1"]  # 0x108
HP_ID = BACKGROUND_IDS["BG_Fast"]  # 0x080: beats every loop frame
LP_ID = BACKGROUND_IDS["BG_Sporadic"]  # 0x300: loses to every loop frame
EXACT = 1e-12  # "exactly", in seconds


# -- reference bit timing, from the specification ------------------------

def ref_crc15(bits) -> int:
    """CRC-15/CAN, bit by bit (Bosch CAN 2.0 part A, 3.1.1)."""
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def _int_bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def ref_unstuffed(frame: CanFrame) -> list[int]:
    """SOF..CRC of a data frame, 0 dominant."""
    if frame.is_extended:
        head = ([0] + _int_bits(frame.arbitration_id >> 18, 11) + [1, 1]
                + _int_bits(frame.arbitration_id & 0x3FFFF, 18) + [0, 0, 0])
    else:
        head = [0] + _int_bits(frame.arbitration_id, 11) + [0, 0, 0]
    bits = head + _int_bits(frame.dlc, 4)
    for byte in frame.data:
        bits += _int_bits(byte, 8)
    return bits + _int_bits(ref_crc15(bits), 15)


def ref_stuffed(bits: list[int]) -> list[int]:
    """What the transmitter puts on the wire: after 5 equal bits on the wire, their complement."""
    out: list[int] = []
    for b in bits:
        out.append(b)
        if len(out) >= 5 and len(set(out[-5:])) == 1:
            out.append(1 - b)
    return out


def ref_bits(frame: CanFrame) -> int:
    """Bus length: stuffed SOF..CRC + CRC delimiter 1 + ACK 2 + EOF 7 + IFS 3."""
    return len(ref_stuffed(ref_unstuffed(frame))) + 13


# -- the harness -------------------------------------------------------------

class Source:
    """Stub sender: hands each scheduled frame to the bus at its time."""

    kind = "stub"
    inputs = ()
    outputs = ("tx",)

    def __init__(self, name: str, schedule):
        self.name = name
        self.schedule = sorted(schedule, key=lambda e: e[0])
        self.i = 0
        self.state = None

    def _next(self):
        return self.schedule[self.i][0] if self.i < len(self.schedule) else None

    def on_start(self, now):
        return Step(wake=self._next())

    def on_timer(self, now):
        sends = []
        while self.i < len(self.schedule) and self.schedule[self.i][0] <= now:
            sends.append(Send("tx", self.schedule[self.i][1]))
            self.i += 1
        return Step(sends=tuple(sends), wake=self._next())

    def on_message(self, now, port, msg):  # pragma: no cover - has no inputs
        raise AssertionError("a source receives nothing")


class Sink:
    """Stub receiver: records (arrival time, frame)."""

    kind = "stub"
    inputs = ("rx",)
    outputs = ()

    def __init__(self, name: str):
        self.name = name
        self.got: list[tuple[float, BusFrame]] = []
        self.state = None

    def on_start(self, now):
        return Step()

    def on_timer(self, now):
        return Step()

    def on_message(self, now, port, msg):
        self.got.append((now, msg))
        return Step()


class Run:
    """Result of :func:`run_bus`: the bus, its records, what each sink got."""

    def __init__(self, bus, telemetry, sinks):
        self.bus = bus
        self.frames = [r for n, r in telemetry if n == "bus" and r["ch"] == "bus"]
        self.errors = [r for n, r in telemetry if n == "bus" and r["ch"] == "bus_error"]
        self.telemetry = telemetry
        self.got = {name: s.got for name, s in sinks.items()}
        self.tbit = 1.0 / bus.config.bitrate

    def frame(self, fid):
        recs = [r for r in self.frames if r["id"] == fid]
        assert len(recs) == 1, f"expected one delivered frame 0x{fid:X}, got {len(recs)}"
        return recs[0]


def bf(frame: CanFrame, sender: str, t: float, k: int = -1, t_sample: float | None = None):
    return (t, BusFrame(frame, sender, k, t if t_sample is None else t_sample, t))


def run_bus(schedules: dict, bitrate=500_000, accept=None, until=math.inf, **config) -> Run:
    """Host the bus between stub senders (``schedules``: name -> [(t, BusFrame)]) and a sink ``rx``."""
    if accept is None:  # every standard id and every id scheduled
        accept = set(range(0x800)) | {m.frame.arbitration_id for sched in schedules.values() for _, m in sched}
    cfg = BusConfig(bitrate=bitrate, senders=tuple(schedules), receivers={"rx": accept}, **config)
    bus = CanBusNode(cfg, codec=CODEC)
    sources = [Source(name, sched) for name, sched in schedules.items()]
    sinks = {"rx": Sink("rx")}
    links = [f"{s}.tx -> bus.tx_{s}" for s in schedules] + ["bus.rx_rx -> rx.rx"]
    rt = InProcessRuntime(Wiring([bus, *sources, *sinks.values()], links)).run(until=until)
    return Run(bus, rt.telemetry, sinks)


# hand-worked frames ----------------------------------------------------------
#
# ZERO: id 0x000, 8 bytes 0x00. Unstuffed SOF..CRC = 34 + 64 = 98 bits:
#   SOF + id + RTR + IDE + r0 = 15 zeros -> a stuff bit after every 5: 3
#   (the third stuff bit, a 1, runs into DLC = 1000's leading 1);
#   DLC's "000" + 64 data zeros = 67 zeros -> 13 stuff bits, 2 zeros left;
#   CRC = 0x145B = 001010001011011 -> "00" + "00" is a run of 4: none.
#   16 stuff bits, 98 + 16 + 13 = 127 bits.
# ALT: id 0x2AA = 01010101010, 8 bytes 0x55 = 01010101: every bit alternates
#   but SOF+id start "00" and id's last 0 + RTR IDE r0 = "0000" (4: no stuff),
#   DLC 1000 + data "0101..." gives "0000" again; the data field alternates;
#   CRC = 0x251C = 010010100011100 has no run over 3.
#   0 stuff bits, 98 + 0 + 13 = 111 bits.
ZERO = CanFrame(0x000, bytes(8))
ALT = CanFrame(0x2AA, bytes([0x55] * 8))
HAND = {"zero": (ZERO, 127, 0x145B), "alternating": (ALT, 111, 0x251C)}


@pytest.mark.parametrize("name", HAND)
def test_hand_worked_frames_bit_counts(name):
    frame, bits, crc = HAND[name]
    raw = ref_unstuffed(frame)
    assert len(raw) == 98 == unstuffed_length(8)
    assert ref_crc15(raw[:-15]) == crc
    data = raw[19:83]
    assert len(ref_stuffed(data)) - 64 == (12 if name == "zero" else 0)  # the data field on its own
    assert ref_bits(frame) == bits
    assert frame_bit_length(frame) == bits  # the protocol package agrees
    assert bits <= worst_case_bits(8) == 135


@pytest.mark.parametrize("bitrate", VALID_BITRATES)
@pytest.mark.parametrize("name", HAND)
def test_frame_holds_the_bus_for_its_exact_bit_length(name, bitrate):
    frame, bits, _ = HAND[name]
    tb = 1.0 / bitrate
    t0 = 1e-3
    filler = CanFrame(0x7FF, bytes(8))  # queued after X's SOF: starts when X's interframe space ends
    run = run_bus({"a": [bf(frame, "a", t0)], "b": [bf(filler, "b", t0 + 1.5 * tb)]}, bitrate)
    x, y = run.frame(frame.arbitration_id), run.frame(0x7FF)
    assert x["bits"] == bits and y["bits"] == ref_bits(filler)
    assert x["t_start"] == pytest.approx(t0 + tb, abs=EXACT)  # one bit of SOF synchronisation
    duration = y["t_start"] - x["t_start"]
    assert duration == pytest.approx(bits / bitrate, abs=EXACT)  # e.g. 127 bit at 125k = 1.016 ms
    got = {msg.frame.arbitration_id: t for t, msg in run.got["rx"]}
    assert got[frame.arbitration_id] == pytest.approx(t0 + tb + (bits - 3) * tb, abs=EXACT)
    assert x["t_deliver"] == got[frame.arbitration_id]
    assert got[0x7FF] == pytest.approx(y["t_start"] + (y["bits"] - 3) * tb, abs=EXACT)
    assert run.bus.stats["busy_time"] == pytest.approx((bits + y["bits"]) * tb, abs=EXACT)


def test_frame_durations_in_seconds():
    # the table a reader can check by hand: bits / bitrate
    for bitrate, zero, alt in ((125_000, 1016e-6, 888e-6), (250_000, 508e-6, 444e-6),
                               (500_000, 254e-6, 222e-6), (1_000_000, 127e-6, 111e-6)):
        run = run_bus({"a": [bf(ZERO, "a", 0.0), bf(ALT, "a", 0.0)]}, bitrate)
        z, a = run.frame(0x000), run.frame(0x2AA)
        assert a["t_start"] - z["t_start"] == pytest.approx(zero, abs=EXACT)  # zero id wins, then alt
        assert run.bus.stats["busy_time"] == pytest.approx(zero + alt, abs=EXACT)


# -- worst case and a long random run ---------------------------------------------

def _random_traffic(rng, n, senders=("a", "b"), mean_gap=300e-6):
    """Random frames (ids disjoint per sender, some extended, stuffing-heavy data too)."""
    patterns = [bytes(8), b"\xff" * 8, b"\x0f" * 8, b"\xf0" * 8, b"\x78" * 8, b"\x3c" * 8, b"\x83\xe0\xf8\x3e" * 2]
    schedules = {s: [] for s in senders}
    t = 0.0
    for i in range(n):
        s = i % len(senders)
        t += float(rng.exponential(mean_gap))
        dlc = int(rng.integers(0, 9))
        if rng.random() < 0.3:
            data = patterns[int(rng.integers(len(patterns)))][:dlc]
        else:
            data = rng.integers(0, 256, dlc, dtype=np.uint8).tobytes()
        if rng.random() < 0.2:
            fid = int(rng.integers(0x400, 1 << 28)) * len(senders) + s  # > 0x7FF: tells the formats apart
            frame = CanFrame(fid, data, is_extended=True)
        else:
            fid = int(rng.integers(0, 0x800 // len(senders))) * len(senders) + s
            frame = CanFrame(fid, data)
        schedules[senders[s]].append(bf(frame, senders[s], t, k=i))
    return schedules


def _check_no_overlap_and_priority(run: Run):
    """Frames never overlap; every frame pending at a start has a higher (or, queued later, equal) key."""
    recs = sorted(run.frames, key=lambda r: r["t_start"])
    ts = np.array([r["t_start"] for r in recs])
    tq = np.array([r["t_queued"] for r in recs])
    ends = ts + np.array([r["bits"] for r in recs]) * run.tbit
    assert np.all(ts[1:] >= ends[:-1] - EXACT), "two frames on the bus at once"
    keys = np.array([arbitration_key(CanFrame(r["id"], bytes.fromhex(r["data"]), r["id"] > 0x7FF)) for r in recs])
    for i in range(len(recs)):
        waiting = (ts > ts[i]) & (tq < ts[i])
        assert np.all(keys[waiting] >= keys[i]), f"priority inversion at t = {ts[i]}"
        same = waiting & (keys == keys[i])  # the same id queued twice by one node: first in, first out
        assert np.all(tq[same] >= tq[i]), f"same id out of order at t = {ts[i]}"
    return ts, tq, ends


def test_worst_case_formula_bounds_every_frame_of_a_long_random_run():
    rng = np.random.default_rng(7)
    schedules = _random_traffic(rng, 1500)
    run = run_bus(schedules, 500_000)
    sent = {msg.k: msg.frame for sched in schedules.values() for _, msg in sched}
    assert len(run.frames) == len(sent) == len(run.got["rx"])  # every frame delivered, once
    longest = 0
    for r in run.frames:
        frame = sent[r["k"]]
        assert r["id"] == frame.arbitration_id
        ext = frame.is_extended
        assert unstuffed_length(frame.dlc, ext) + 13 <= r["bits"] <= worst_case_bits(frame.dlc, ext)
        assert r["bits"] == ref_bits(frame)
        longest = max(longest, r["bits"] - worst_case_bits(frame.dlc, ext))
    assert longest <= 0
    _check_no_overlap_and_priority(run)
    for t, msg in run.got["rx"]:
        r = next(x for x in run.frames if x["k"] == msg.k)
        assert t == pytest.approx(r["t_start"] + (r["bits"] - 3) * run.tbit, abs=EXACT)
        assert r["t_start"] > r["t_queued"]


# -- two-node arbitration ---------------------------------------------------------------

@pytest.mark.parametrize("bitrate", (125_000, 1_000_000))
@pytest.mark.parametrize("lag", (0.0, 0.4, 0.999))  # second frame queued within the same bit
@pytest.mark.parametrize("low_first", (True, False))
def test_two_node_arbitration_lower_id_wins_loser_waits_exactly(bitrate, lag, low_first):
    tb = 1.0 / bitrate
    low = CODEC.encode_actuation("l1", 0.5, 1)  # 0x108
    high = CODEC.encode_sample("l1", -2.25, 1)  # 0x110
    t0 = 2e-3
    first, second = (low, high) if low_first else (high, low)
    run = run_bus({"a": [bf(first, "a", t0)], "b": [bf(second, "b", t0 + lag * tb)]}, bitrate)
    w, l = run.frame(low.arbitration_id), run.frame(high.arbitration_id)
    assert w["t_start"] == pytest.approx(t0 + tb, abs=EXACT)
    assert w["bits"] == ref_bits(low)
    # the loser waits the winner's frame plus its interframe space, exactly
    assert l["t_start"] == pytest.approx(w["t_start"] + ref_bits(low) * tb, abs=EXACT)
    order = [msg.frame.arbitration_id for _, msg in run.got["rx"]]
    assert order == [low.arbitration_id, high.arbitration_id]


def test_transmission_is_non_preemptive():
    tb = 2e-6
    low = CODEC.encode_actuation("l1", 0.5, 1)  # 0x108
    high = CODEC.encode_sample("l1", 0.5, 1)  # 0x110
    t0 = 1e-3
    # the higher-priority frame arrives just after the other's SOF: it waits
    run = run_bus({"a": [bf(high, "a", t0)], "b": [bf(low, "b", t0 + 1.001 * tb)]})
    h, l = run.frame(high.arbitration_id), run.frame(low.arbitration_id)
    assert h["t_start"] == pytest.approx(t0 + tb, abs=EXACT)
    assert l["t_start"] == pytest.approx(h["t_start"] + ref_bits(high) * tb, abs=EXACT)


def test_three_frames_queued_while_busy_go_in_id_order_back_to_back():
    tb = 2e-6
    block = CanFrame(0x7F0, bytes(8))
    frames = [CanFrame(0x300, b"\x01"), CanFrame(0x100, b"\x02\x03"), CanFrame(0x200, b"")]
    run = run_bus({"a": [bf(block, "a", 0.0)], "b": [bf(f, "b", 10e-6 + i * 7e-6) for i, f in enumerate(frames)]})
    recs = sorted(run.frames, key=lambda r: r["t_start"])
    assert [r["id"] for r in recs] == [0x7F0, 0x100, 0x200, 0x300]
    for a, b in zip(recs, recs[1:]):
        assert b["t_start"] == pytest.approx(a["t_start"] + a["bits"] * tb, abs=EXACT)


# -- bus load ------------------------------------------------------------------------------

# periods and offsets in bits, so the load is the same at every bitrate (about 2/3)
LOAD_SOURCES = (("BG_Fast", 300, 0), ("BG_Status", 1100, 40), ("BG_Sporadic", 700, 100))


@pytest.mark.parametrize("bitrate", VALID_BITRATES)
def test_measured_utilisation_equals_sum_of_frame_times_over_periods(bitrate):
    tb = 1.0 / bitrate
    window = 300_000 * tb  # 1000 periods of the fastest source
    sources = tuple(BackgroundSource(m, p * tb, offset=o * tb) for m, p, o in LOAD_SOURCES)
    run = run_bus({}, bitrate, background=sources, until=window)
    expected = 0.0
    longest = 0
    for src in sources:
        fid = BACKGROUND_IDS[src.message]
        recs = [r for r in run.frames if r["id"] == fid]
        releases = math.floor((window - src.offset) / src.period) + 1
        assert releases - 1 <= len(recs) <= releases
        # released exactly on the grid offset + n T
        tq = np.array([r["t_queued"] for r in recs])
        np.testing.assert_allclose(tq, src.offset + src.period * np.arange(len(recs)), rtol=0, atol=1e-9)
        bits = []
        for r in recs:
            frame = CanFrame(fid, bytes.fromhex(r["data"]))
            assert r["bits"] == ref_bits(frame)
            bits.append(r["bits"])
        expected += np.mean(bits) * tb / src.period  # C_i / T_i
        longest = max(longest, max(bits))
    # measured: the bus's busy intervals inside the window, from its telemetry
    busy = sum(max(0.0, min(r["t_start"] + r["bits"] * tb, window) - r["t_start"]) for r in run.frames)
    measured = busy / window
    assert abs(measured - expected) * window <= longest * tb  # to within one frame
    assert 0.60 < measured < 0.75
    assert abs(run.bus.stats["busy_time"] - busy) <= longest * tb
    _check_no_overlap_and_priority(run)


def test_sporadic_source_load_matches_its_mean_rate():
    tb = 2e-6
    window = 20.0
    src = BackgroundSource("BG_Sporadic", 5e-3, sporadic=True)
    counts = []
    for seed in (1, 2):
        run = run_bus({}, 500_000, background=(src,), until=window, seed=seed)
        n = len(run.frames)
        mean = window / src.period  # 4000
        assert abs(n - mean) < 5 * math.sqrt(mean)
        busy = sum(r["bits"] for r in run.frames) * tb
        c = np.mean([r["bits"] for r in run.frames]) * tb
        assert busy / window == pytest.approx(c / src.period, rel=5 / math.sqrt(mean))
        gaps = np.diff([r["t_queued"] for r in run.frames])
        assert gaps.std() == pytest.approx(src.period, rel=0.1)  # exponential: std = mean
        counts.append(n)
    assert counts[0] != counts[1]


# -- delay injection ----------------------------------------------------------------------

def _loop_schedule(rng, n, h, bitrate, tau_range, send_after=None):
    """M2 of samples k = 0..n-1 from a controller stub, and the delays to inject."""
    tb = 1.0 / bitrate
    taus = rng.uniform(*tau_range, n)
    sched, frames = [], []
    for k in range(n):
        frame = CODEC.encode_actuation("l1", float(rng.uniform(-5, 5)), k % 256)
        t_s = 0.01 + k * h
        release = t_s + taus[k] - (ref_bits(frame) - 2) * tb
        t_send = t_s + 1e-4 if send_after is None else release + send_after * tb
        sched.append((t_send, BusFrame(frame, "ctrl", k, t_s, t_send)))
        frames.append((t_s, release, frame))
    return sched, frames, taus


@pytest.mark.parametrize("bitrate", VALID_BITRATES)
def test_injected_delay_exact_on_an_idle_bus(bitrate):
    rng = np.random.default_rng(3)
    sched, frames, taus = _loop_schedule(rng, 40, 10e-3, bitrate, (2e-3, 9e-3))
    run = run_bus({"ctrl": sched}, bitrate, inject={M2_ID: tuple(taus)})
    got = {msg.k: t for t, msg in run.got["rx"]}
    for k, (t_s, release, _) in enumerate(frames):
        assert got[k] == pytest.approx(t_s + taus[k], abs=EXACT)
        rec = next(r for r in run.frames if r["k"] == k)
        assert rec["t_queued"] == pytest.approx(release, abs=EXACT)  # held until t_s + tau - lead
        assert rec["t_start"] == pytest.approx(release + 1 / bitrate, abs=EXACT)
    assert run.bus.stats["late_injections"] == 0


# (other frame id, queued at release + lag bits, expected MAC delay in bits as a function of its length C)
MAC_CASES = {
    "higher id holds the bus": (HP_ID, -10.0, lambda c: c - 10),
    "higher id in the same bit": (HP_ID, 0.5, lambda c: c),
    "lower id holds the bus (non-preemptive)": (LP_ID, -10.0, lambda c: c - 10),
    "lower id in the same bit": (LP_ID, 0.5, lambda c: 0),
}


@pytest.mark.parametrize("case", MAC_CASES)
def test_injected_delay_plus_mac_delay_on_a_busy_bus(case):
    fid, lag, mac_bits = MAC_CASES[case]
    bitrate = 250_000
    tb = 1.0 / bitrate
    rng = np.random.default_rng(5)
    sched, frames, taus = _loop_schedule(rng, 30, 10e-3, bitrate, (3e-3, 8e-3))
    other = []
    for k, (_, release, _) in enumerate(frames):
        data = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        other.append(bf(CanFrame(fid, data), "other", release + lag * tb, k=1000 + k))
    run = run_bus({"ctrl": sched, "other": other}, bitrate, inject={M2_ID: tuple(taus)})
    got = {msg.k: t for t, msg in run.got["rx"]}
    for k, (t_s, _, _) in enumerate(frames):
        c = ref_bits(other[k][1].frame)
        mac = got[k] - (t_s + taus[k])
        assert mac == pytest.approx(mac_bits(c) * tb, abs=EXACT), k
        assert mac >= -EXACT
    assert run.bus.stats["late_injections"] == 0
    _check_no_overlap_and_priority(run)


def test_a_late_m2_is_counted_and_sent_as_soon_as_physically_possible():
    bitrate = 500_000
    tb = 1.0 / bitrate
    rng = np.random.default_rng(11)
    sched, frames, taus = _loop_schedule(rng, 25, 10e-3, bitrate, (1e-3, 5e-3), send_after=3.3)
    run = run_bus({"ctrl": sched}, bitrate, inject={M2_ID: tuple(taus)})
    assert run.bus.stats["late_injections"] == 25
    got = {msg.k: t for t, msg in run.got["rx"]}
    for k, (t_s, release, frame) in enumerate(frames):
        t_send = sched[k][0]
        # queued on receipt: SOF one bit later, delivered at the end of its EOF
        assert got[k] == pytest.approx(t_send + (ref_bits(frame) - 2) * tb, abs=EXACT)
        assert got[k] - (t_s + taus[k]) == pytest.approx(3.3 * tb, abs=EXACT)


@pytest.mark.parametrize("how", ("interframe space ends", "arbitration pending"))
def test_injected_frame_is_never_delivered_before_its_injected_time(how):
    bitrate = 125_000
    tb = 1.0 / bitrate
    rng = np.random.default_rng(13)
    sched, frames, taus = _loop_schedule(rng, 10, 10e-3, bitrate, (3e-3, 8e-3))
    other = []
    for k, (_, release, _) in enumerate(frames):
        frame = CanFrame(LP_ID, bytes(8))
        if how == "interframe space ends":  # its busy time ends half a bit after the release
            t = release + 0.5 * tb - (1 + ref_bits(frame)) * tb
        else:  # queued on an idle bus half a bit before the release: its SOF is half a bit after it
            t = release - 0.5 * tb
        other.append(bf(frame, "other", t, k=1000 + k))
    run = run_bus({"ctrl": sched, "other": other}, bitrate, inject={M2_ID: tuple(taus)})
    got = {msg.k: t for t, msg in run.got["rx"]}
    early = [(t_s + taus[k]) - got[k] for k, (t_s, _, _) in enumerate(frames)]
    assert max(early) <= EXACT, f"delivered up to {max(early) / tb:.2f} bit before t_sample + tau"


def test_m2_handed_over_exactly_at_release_is_on_time_and_not_late():
    bitrate = 500_000
    tb = 1.0 / bitrate
    frame = CODEC.encode_actuation("l1", 1.25, 0)
    t_s, tau = 0.01, 3e-3
    bits = frame_bit_length(frame)
    release = t_s + tau - (bits - INTERFRAME_BITS + 1) * tb  # the bus's own arithmetic
    run = run_bus({"ctrl": [(release, BusFrame(frame, "ctrl", 0, t_s, release))]}, bitrate, inject={M2_ID: (tau,)})
    assert run.got["rx"][0][0] == pytest.approx(t_s + tau, abs=EXACT)
    assert run.bus.stats["late_injections"] == 0


# -- bit errors ------------------------------------------------------------------------------

def _isolated_schedule(rng, n, spacing):
    return {"a": [bf(CanFrame(int(rng.integers(0, 0x800)), rng.integers(0, 256, int(rng.integers(0, 9)),
                                                                        dtype=np.uint8).tobytes()),
                     "a", i * spacing, k=i) for i in range(n)]}


def _error_run(ber, seed, n=600):
    sched = _isolated_schedule(np.random.default_rng(17), n, 5e-3)
    return sched, run_bus(sched, 500_000, bit_error_rate=ber, seed=seed)


@pytest.fixture(scope="module")
def error_run():
    return _error_run(3e-3, seed=4)


def test_bit_errors_every_corrupted_frame_is_retransmitted_and_delivered(error_run):
    sched, run = error_run
    tb = run.tbit
    n = len(sched["a"])
    assert sorted(msg.k for _, msg in run.got["rx"]) == list(range(n))  # each delivered exactly once
    assert len(run.frames) == n
    n_err = len(run.errors)
    assert n_err == run.bus.stats["errors"] == sum(r["retries"] for r in run.frames)
    assert n_err > 50
    by_k: dict[int, list] = {}
    for e in run.errors:
        by_k.setdefault(e["k"], []).append(e)
    lost_total = 0.0
    for r in run.frames:
        attempts = sorted(by_k.get(r["k"], []), key=lambda e: e["t"])
        assert len(attempts) == r["retries"]
        t = r["t_queued"] + tb  # first SOF on the idle bus
        for e in attempts:
            assert e["t"] == pytest.approx(t, abs=EXACT)
            assert 0 <= e["bit"] < r["bits"] - INTERFRAME_BITS  # inside the frame, before the IFS
            # bus time lost = the bits up to the bad one + error frame (6 + 6 + 8 + 3 = 23)
            lost = error_recovery_duration(BitTiming(500_000), e["bit"] + 1)
            assert e["lost"] == pytest.approx(lost, abs=EXACT)
            assert e["lost"] == pytest.approx((e["bit"] + 1 + error_frame_bits()) * tb, abs=EXACT)
            lost_total += e["lost"]
            t += e["lost"]  # the retransmission arbitrates when the error frame's IFS ends
        assert r["t_start"] == pytest.approx(t, abs=EXACT)
    busy = sum(r["bits"] for r in run.frames) * tb + lost_total
    assert run.bus.stats["busy_time"] == pytest.approx(busy, abs=1e-9)


def test_bit_error_count_matches_the_per_bit_rate(error_run):
    sched, run = error_run
    ber = 3e-3
    # every attempt (failed or not) of frame r risks the bits before its ACK delimiter..EOF
    p = []
    for r in run.frames:
        exposed = r["bits"] - INTERFRAME_BITS - 1
        p += [1 - (1 - ber) ** exposed] * (r["retries"] + 1)
    p = np.array(p)
    expected, sd = p.sum(), math.sqrt((p * (1 - p)).sum())
    assert abs(len(run.errors) - expected) < 5 * sd
    # the first bad bit is (nearly) uniform over the exposed bits
    frac = [e["bit"] / (next(r for r in run.frames if r["k"] == e["k"])["bits"] - 4) for e in run.errors]
    assert 0.4 < np.mean(frac) < 0.55


def test_no_bit_errors_at_rate_zero():
    sched, run = _error_run(0.0, seed=4, n=200)
    assert run.errors == [] and run.bus.stats["errors"] == 0
    assert all(r["retries"] == 0 for r in run.frames)
    for r in run.frames:
        assert r["t_start"] == pytest.approx(r["t_queued"] + run.tbit, abs=EXACT)


def test_bit_errors_same_seed_reproducible_other_seed_differs(error_run):
    _, run = error_run
    _, again = _error_run(3e-3, seed=4)
    assert again.telemetry == run.telemetry
    _, other = _error_run(3e-3, seed=5)
    assert [(e["k"], e["bit"]) for e in other.errors] != [(e["k"], e["bit"]) for e in run.errors]


def test_bit_errors_under_contention_keep_bus_time_and_priority():
    rng = np.random.default_rng(21)
    schedules = _random_traffic(rng, 800, mean_gap=250e-6)
    run = run_bus(schedules, 500_000, bit_error_rate=2e-3, seed=9)
    tb = run.tbit
    assert len(run.got["rx"]) == len(run.frames) == 800
    assert len(run.errors) == run.bus.stats["errors"] == sum(r["retries"] for r in run.frames) > 20
    busy = sum(r["bits"] for r in run.frames) * tb + sum(e["lost"] for e in run.errors)
    assert run.bus.stats["busy_time"] == pytest.approx(busy, abs=1e-9)
    # nothing starts while an error frame (or a frame) holds the bus
    starts = sorted([(r["t_start"], r["bits"] * tb) for r in run.frames] + [(e["t"], e["lost"]) for e in run.errors])
    for (t0, d0), (t1, _) in zip(starts, starts[1:]):
        assert t1 >= t0 + d0 - EXACT
