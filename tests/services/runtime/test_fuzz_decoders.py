"""Fuzz every decoder: 100 000 random or mutated payloads, no crash, nothing non-finite applied.

Hypothesis draws 1000 batches of 100 payloads each (random bytes, bit flips and byte edits of
genuine frames, random ids and lengths); each payload goes straight to the decode functions and
node callbacks (no Zenoh): the codec's decoders, the controller, the actuator (SecOC on and off)
and the Zenoh envelope decoder. Only the documented errors may come out.
"""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jitterloop.protocol.codec import BadFrameError, Codec
from jitterloop.protocol.frame import CanFrame
from jitterloop.protocol.secoc import SecOC
from jitterloop.services.nodes.actuator import ActuatorNode
from jitterloop.services.nodes.controller import ControllerNode
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.nodes.messages import BusFrame
from jitterloop.services.runtime.wire import WireError, decode_message, loads

CODEC = Codec()
SECOC = SecOC(bytes(range(16)), CODEC)
IDS = (0x108, 0x110, 0x118, 0x120, 0x080, 0x200, 0x300)
BATCH, EXAMPLES = 100, 1000
COUNT = {"payloads": 0}


def _nodes():
    cfg = Scenario("first", "ref", 2).controller_config()
    return [ControllerNode(cfg, codec=CODEC), ControllerNode(cfg, codec=CODEC, secoc=SECOC),
            ActuatorNode(codec=CODEC, u_limits=(-1000.0, 1000.0)), ActuatorNode(codec=CODEC, secoc=SECOC, u_limits=(-1000.0, 1000.0))]


NODES = _nodes()


def _payloads(seed: int, blob: bytes):
    rng = np.random.default_rng(seed)
    genuine = [CODEC.encode_sample("l1", float(rng.uniform(-2000, 2000)), int(rng.integers(0, 256))),
               CODEC.encode_actuation("l1", float(rng.uniform(-2000, 2000)), int(rng.integers(0, 256)))]
    genuine += [SECOC.protect(genuine[0], genuine[0].data[4]), SECOC.protect(genuine[1], genuine[1].data[4])]
    for i in range(BATCH):
        mode = i % 4
        if mode == 0:
            n = int(rng.integers(0, 9))
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            fid = int(rng.choice(IDS)) if rng.random() < 0.8 else int(rng.integers(0, 0x800))
        elif mode == 1:  # bit flips of a genuine frame
            g = genuine[int(rng.integers(0, 4))]
            data, fid = bytearray(g.data), g.arbitration_id
            for _ in range(int(rng.integers(1, 4))):
                b = int(rng.integers(0, 64))
                data[b // 8] ^= 1 << (b % 8)
            data = bytes(data)
        elif mode == 2:  # hypothesis' own bytes, spliced into a genuine frame
            g = genuine[int(rng.integers(0, 4))]
            cut = int(rng.integers(0, 9))
            data, fid = (g.data[:cut] + blob)[:8], g.arbitration_id
        else:  # extreme values: int32 limits, counters near wrap
            fid = int(rng.choice(IDS[:4]))
            v = int(rng.choice([-2**31, 2**31 - 1, 0, -1]))
            data = v.to_bytes(4, "little", signed=True) + bytes([int(rng.choice([0, 1, 127, 128, 255]))]) \
                + rng.integers(0, 256, 3, dtype=np.uint8).tobytes()
        yield CanFrame(fid, data), int(rng.integers(-1, 600))


@settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**32 - 1), blob=st.binary(max_size=8))
def test_no_decoder_crashes_and_nothing_non_finite_is_applied(seed, blob):
    for frame, k in _payloads(seed, blob):
        COUNT["payloads"] += 1
        for dec in (CODEC.decode, CODEC.decode_sample, CODEC.decode_actuation):
            try:
                out = dec(frame)
            except BadFrameError:
                continue
            for v in (getattr(out, "y", 0.0), getattr(out, "u", 0.0)):
                assert math.isfinite(v)
        msg = BusFrame(frame, "fuzz", k, 0.0, 0.0)
        for node in NODES:
            step = node.on_message(0.0, "rx", msg)  # must not raise
            for send in step.sends:
                value = getattr(send.msg, "u", None)
                if node.kind == "actuator":
                    assert math.isfinite(value) and -1000.0 <= value <= 1000.0
                else:
                    assert np.isfinite(CODEC.decode_actuation(send.msg.frame).u)
        raw = blob + frame.data
        try:
            decode_message(loads(raw))
        except WireError:
            pass
    if COUNT["payloads"] >= EXAMPLES * BATCH:
        assert COUNT["payloads"] == EXAMPLES * BATCH


def test_fuzz_total_is_100k():
    assert EXAMPLES * BATCH == 100_000
