"""The wire format: round trips, every rejection reason, keys, receiver filters."""

from __future__ import annotations

import math
import pickle

import msgpack
import numpy as np
import pytest

from protocol import wire
from protocol.wire import (
    MAX_AGES,
    MAX_PAYLOAD,
    MAX_PLAN,
    MAX_SENSED_PAYLOAD,
    MAX_TIME,
    REJECT_REASONS,
    WIRE_VERSION,
    Body,
    Clock,
    Control,
    Gate,
    Observation,
    Odometry,
    RateLimiter,
    RejectCounter,
    Sensed,
    SeqFilter,
    State,
    WireError,
    decode,
    encode,
)

STATE = State("a01", 1_700_000_000_000_000_000, 42, 12.5, -3.25, 4.0, 0.5, 0.8, -1.2, True, False)
BODIES = (Body("a02", 1.0, 2.0, 0.1, 0.5, False), Body("b01", -1.0, 0.0, 3.0, 0.3, True))
MESSAGES = [
    STATE,
    State("a01", 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, True, nc=True),
    Control("a01", 7, 3, 1.05, -0.25, 9.5),
    Control("a01", 7, 3, 1.05, -0.25, 9.5, step=12, rejected=4, misses=1, ages=(0.0, 0.25, 3.5)),
    Odometry(3.0, 1.5, -2.5, 3.1, 60),
    Sensed(2.0, (Body("a02", 1.0, 2.0, 0.1, 0.5, False), Body("b01", -1.0, 0.0, 3.0, 0.3, True))),
    Sensed(0.0, ()),
    Clock(10.0, 1000, 4.0, True),
    Observation(4.5, 45, 1.5, -2.5, 3.1, BODIES, n_rx=7),
    Observation(0.0, 0, 0.0, 0.0, 0.0, ()),
]

# The State fields in wire order, as a raw msgpack array, to forge payloads.
RAW_STATE = [WIRE_VERSION, 1, "a01", 5, 1, 0.5, 1.0, 2.0, 0.3, 0.2, 0.1, True, False, False,
             False, False]
STATE_FIELDS = ["sender", "incarnation", "seq", "t", "x", "y", "theta", "u", "phi", "b", "mu",
                "nc", "jam", "b_silent"]
# The same for Control (tag 2) and Observation (tag 6).
RAW_CONTROL = [WIRE_VERSION, 2, "a01", 5, 1, 0.5, 0.25, -0.5, 3, 0, 0, [0.1, 0.2], [0.2, -0.4]]
CONTROL_FIELDS = ["sender", "incarnation", "seq", "t", "u", "omega", "step", "rejected", "misses",
                  "ages", "plan"]
RAW_OBS = [WIRE_VERSION, 6, 0.5, 5, 1.0, 2.0, 0.3, [["a02", 1.0, 2.0, 0.0, 0.0, False]], 1]
OBS_FIELDS = ["t", "step", "x", "y", "theta", "bodies", "n_rx"]


def forge(_raw=RAW_STATE, _fields=STATE_FIELDS, **changes) -> bytes:
    """A State payload (or another raw message) with some fields replaced by name."""
    raw = list(_raw)
    for name, v in changes.items():
        raw[2 + _fields.index(name)] = v
    return msgpack.packb(raw)


def forge_control(**changes) -> bytes:
    return forge(RAW_CONTROL, CONTROL_FIELDS, **changes)


def forge_obs(**changes) -> bytes:
    return forge(RAW_OBS, OBS_FIELDS, **changes)


def reason(payload, expected=None) -> str:
    with pytest.raises(WireError) as e:
        decode(payload, expected)
    return e.value.reason


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    payload = encode(msg)
    n = 2 + len(wire._SCHEMAS[type(msg)][1])
    # one flat array: a fixarray up to 15 items, then array 16 (State has 16)
    assert payload[:1 if n < 16 else 3] == (bytes([0x90 + n]) if n < 16
                                           else b"\xdc" + n.to_bytes(2, "big"))
    assert decode(payload) == msg
    assert decode(payload, type(msg)) == msg


def test_sensed_bodies_are_named_and_equal_to_plain_tuples():
    m = Sensed(1.0, (("a02", 1.0, 2.0, 0.1, 0.5, False),))
    out = decode(encode(m), Sensed)
    assert out == m
    assert out.bodies[0].id == "a02" and out.bodies[0].is_b is False


def test_ints_accepted_for_floats_and_returned_as_floats():
    out = decode(forge(x=3, t=0))
    assert out.x == 3.0 and type(out.x) is float and type(out.t) is float


def test_encode_accepts_numpy_scalars():
    m = State("a01", np.int64(1), np.int64(2), np.float64(0.5), np.float32(1.5), 2.0, 0.0,
              0.25, 0.0, np.bool_(True), False)
    out = decode(encode(m))
    assert out.seq == 2 and out.x == 1.5 and out.b is True
    assert type(out.seq) is int and type(out.b) is bool


def test_biggest_sensed_fits():
    bodies = tuple(Body("x" * 32, 1e6, -1e6, math.pi, -1e3, True) for _ in range(wire.MAX_BODIES))
    payload = encode(Sensed(1e9, bodies))
    assert MAX_PAYLOAD < len(payload) <= MAX_SENSED_PAYLOAD
    assert len(decode(payload, Sensed).bodies) == wire.MAX_BODIES


def test_state_is_compact():
    assert len(encode(STATE)) < 100


# ------------------------------------------------------------------ State.nc, Control, Observation


_STATE_FLAGS = ("nc", "jam", "b_silent")  # our additions to the paper's State


@pytest.mark.parametrize("flag", _STATE_FLAGS)
def test_state_flag_round_trip(flag):
    at = 2 + STATE_FIELDS.index(flag)
    for v in (False, True):
        # the other flags the opposite way: a field read from the wrong slot shows
        others = {f: not v for f in _STATE_FLAGS if f != flag}
        m = State("a01", 3, 9, 1.0, 2.0, 3.0, 0.5, 0.25, -0.5, True, False, **others,
                  **{flag: v})
        payload = encode(m)
        raw = msgpack.unpackb(payload)
        assert len(raw) == 2 + len(STATE_FIELDS) and raw[at] is v
        out = decode(payload, State)
        assert out == m and getattr(out, flag) is v and type(getattr(out, flag)) is bool
    assert getattr(State("a01", 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False), flag) is False
    assert getattr(decode(forge(**{flag: True})), flag) is True


@pytest.mark.parametrize("flag", _STATE_FLAGS)
@pytest.mark.parametrize("bad", [0, 1, None, "true", 0.0, 1.0, [], {}])
def test_state_flag_must_be_bool(flag, bad):
    assert reason(forge(**{flag: bad})) == "schema"


def test_pre_change_arities_rejected():
    # A State without b_silent (or without jam too), or a Control without
    # step/rejected/misses/ages (or without its plan), is a schema error.
    assert reason(msgpack.packb(RAW_STATE[:-1])) == "schema"
    assert reason(msgpack.packb(RAW_STATE[:-2])) == "schema"
    assert reason(msgpack.packb([1, 2, "a01", 5, 1, 0.5, 0.25, -0.5])) == "schema"
    assert reason(msgpack.packb(RAW_CONTROL[:-1])) == "schema"
    assert reason(msgpack.packb([*RAW_CONTROL, 0])) == "schema"
    assert reason(msgpack.packb(RAW_OBS[:-1])) == "schema"
    assert reason(msgpack.packb([*RAW_OBS, 0])) == "schema"


def test_control_new_fields_round_trip():
    m = Control("a01", 7, 3, 1.05, -0.25, 9.5, step=2**63 - 1, rejected=17, misses=2,
                ages=(0.0, 0.5, MAX_TIME))
    out = decode(encode(m), Control)
    assert out == m
    assert (out.step, out.rejected, out.misses) == (2**63 - 1, 17, 2)
    assert type(out.ages) is tuple and all(type(a) is float for a in out.ages)
    raw = msgpack.unpackb(encode(m))
    assert len(raw) == 2 + 11 and raw[8:11] == [2**63 - 1, 17, 2] and raw[12] == []
    d = Control("a01", 0, 0, 0.0, 0.0, 0.0)
    assert (d.step, d.rejected, d.misses, d.ages) == (0, 0, 0, ())
    assert decode(encode(d), Control) == d


@pytest.mark.parametrize("n", [0, 1, MAX_AGES])
def test_control_ages_lengths_round_trip(n):
    assert MAX_AGES == 64
    ages = tuple(0.125 * i + 0.5 for i in range(n))
    m = Control("a01", 1, 2, 3.0, 0.5, -0.5, step=4, rejected=0, misses=0, ages=ages)
    payload = encode(m)
    assert len(payload) <= MAX_PAYLOAD
    out = decode(payload, Control)
    assert out == m and out.ages == ages and len(out.ages) == n
    assert decode(forge_control(ages=list(ages)), Control).ages == ages


def test_control_ages_ints_accepted_as_floats():
    out = decode(forge_control(ages=[0, 3, 2**39]), Control)
    assert out.ages == (0.0, 3.0, float(2**39)) and all(type(a) is float for a in out.ages)
    out = decode(encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=(1, 2))), Control)
    assert out.ages == (1.0, 2.0) and all(type(a) is float for a in out.ages)


def test_control_ages_numpy_accepted_by_encode():
    m = Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=(np.float64(0.5), np.float32(1.5), np.int64(2)))
    assert decode(encode(m), Control).ages == (0.5, 1.5, 2.0)
    m = Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=np.array([0.25, 4.0]))
    assert decode(encode(m), Control).ages == (0.25, 4.0)


def test_control_too_many_ages_schema():
    ages = tuple(1.0 for _ in range(MAX_AGES + 1))
    assert reason(forge_control(ages=list(ages))) == "schema"
    assert reason(forge_control(ages=list(ages)), Control) == "schema"
    with pytest.raises(WireError) as e:
        encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=ages))
    assert e.value.reason == "schema"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "+inf", "-inf"])
@pytest.mark.parametrize("where", [0, 1, MAX_AGES - 1])
def test_control_ages_non_finite(bad, where):
    ages = [0.5] * MAX_AGES
    ages[where] = bad
    assert reason(forge_control(ages=ages)) == "non_finite"
    assert reason(forge_control(ages=[bad]), Control) == "non_finite"
    with pytest.raises(WireError) as e:
        encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=tuple(ages)))
    assert e.value.reason == "non_finite"


@pytest.mark.parametrize("bad", [-1e-300, -0.5, -1, -(2**40), MAX_TIME * 1.5, 10**13])
def test_control_ages_out_of_range(bad):
    assert reason(forge_control(ages=[0.5, bad])) == "range"
    with pytest.raises(WireError) as e:
        encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=(bad,)))
    assert e.value.reason == "range"


def test_control_ages_edges_accepted():
    assert decode(forge_control(ages=[0.0, -0.0, MAX_TIME, 0])).ages == (0.0, 0.0, MAX_TIME, 0.0)


@pytest.mark.parametrize("bad", [True, False, None, "1.0", [1.0], [], b"\x01"])
def test_control_ages_element_wrong_type_schema(bad):
    # A bin is refused by the unpacker itself (max_bin_len=0), like in any other field.
    assert reason(forge_control(ages=[0.5, bad])) == ("undecodable" if bad == b"\x01" else "schema")
    if bad != "1.0":  # encode float()s its float fields, so it takes "1.0" as 1.0
        with pytest.raises(WireError) as e:
            encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=(0.5, bad)))
        assert e.value.reason == "schema"


def test_control_ages_bool_schema_even_next_to_value_faults():
    # The element schema check runs before the element value checks.
    assert reason(forge_control(ages=[math.nan, True])) == "schema"
    assert reason(forge_control(ages=[-1.0, False])) == "schema"


@pytest.mark.parametrize("bad", [0.5, 0, None, "ages", True])
def test_control_ages_not_an_array_schema(bad):
    assert reason(forge_control(ages=bad)) == "schema"


def test_control_ages_encode_refuses_non_iterables():
    for bad in (None, 0.5, 3):
        with pytest.raises(WireError) as e:
            encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, ages=bad))
        assert e.value.reason == "schema"


@pytest.mark.parametrize("field", ["step", "rejected", "misses"])
def test_control_counters_are_uints(field):
    assert reason(forge_control(**{field: True})) == "schema"
    assert reason(forge_control(**{field: 1.0})) == "schema"
    assert reason(forge_control(**{field: None})) == "schema"
    assert reason(forge_control(**{field: -1})) == "range"
    assert reason(forge_control(**{field: 2**63})) == "range"
    assert getattr(decode(forge_control(**{field: 2**63 - 1})), field) == 2**63 - 1
    with pytest.raises(WireError) as e:
        encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, **{field: -1}))
    assert e.value.reason == "range"
    with pytest.raises(WireError) as e:
        encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, **{field: True}))
    assert e.value.reason == "schema"


# ------------------------------------------------------------------ Control.plan


@pytest.mark.parametrize("n", [0, 1, 2, MAX_PLAN])
def test_control_plan_round_trip(n):
    plan = tuple(float(v) for v in np.linspace(-1.0, 1.0, 2 * n))
    m = Control("a01", 1, 2, 3.0, 0.5, -0.5, step=4, plan=plan)
    out = decode(encode(m), Control)
    assert out == m and type(out.plan) is tuple and all(type(a) is float for a in out.plan)
    assert decode(forge_control(plan=[0, 1, -2, 3]), Control).plan == (0.0, 1.0, -2.0, 3.0)
    m = Control("a01", 0, 0, 0.0, 0.0, 0.0, plan=np.array([0.25, -4.0]))
    assert decode(encode(m), Control).plan == (0.25, -4.0)


@pytest.mark.parametrize(("bad", "why"), [
    ([0.1], "schema"),  # not (u, ω) pairs
    ([0.1, 0.2, 0.3], "schema"),
    ([0.0] * (2 * MAX_PLAN + 2), "schema"),  # longer than any plan
    ([0.0, True], "schema"),
    ([0.0, None], "schema"),
    ([0.0, "1"], "schema"),
    ([[0.0, 0.0]], "schema"),  # pairs are flat
    (0.5, "schema"),
    (None, "schema"),
    ({}, "schema"),
    ([0.0, math.nan], "non_finite"),
    ([math.inf, 0.0], "non_finite"),
    ([0.0, 1e3 + 1], "range"),
    ([-2e3, 0.0], "range"),
])
def test_control_plan_rejected_with_its_reason(bad, why):
    assert reason(forge_control(plan=bad), Control) == why
    if isinstance(bad, list) and len(bad) % 2 == 0 and len(bad) <= 2 * MAX_PLAN:
        with pytest.raises(WireError) as e:
            encode(Control("a01", 0, 0, 0.0, 0.0, 0.0, plan=tuple(bad)))
        assert e.value.reason == why


def test_control_plan_edges_accepted():
    out = decode(forge_control(plan=[-1e3, 1e3] * MAX_PLAN), Control)
    assert out.plan == (-1e3, 1e3) * MAX_PLAN


def test_observation_round_trip():
    m = Observation(12.5, 125, -3.0, 4.5, -0.75, BODIES, n_rx=3)
    payload = encode(m)
    raw = msgpack.unpackb(payload)
    assert raw[:2] == [WIRE_VERSION, 6] and len(raw) == 2 + 7
    out = decode(payload, Observation)
    assert out == m == decode(payload)
    assert type(out.bodies) is tuple and all(type(b) is Body for b in out.bodies)
    assert out.bodies[1].id == "b01" and out.bodies[1].is_b is True and out.n_rx == 3
    assert Observation(0.0, 0, 0.0, 0.0, 0.0, ()).n_rx == 0
    # Plain tuples for bodies and ints for floats are accepted and normalised.
    out = decode(encode(Observation(1, 2, 3, 4, 0, (("a02", 1, 2, 0, 0, False),))), Observation)
    assert out.bodies[0] == Body("a02", 1.0, 2.0, 0.0, 0.0, False)
    assert type(out.x) is float and type(out.bodies[0].x) is float
    assert decode(forge_obs(), Observation).bodies == (Body("a02", 1.0, 2.0, 0.0, 0.0, False),)


def test_observation_is_not_sensed_nor_odometry():
    p = encode(Observation(0.0, 0, 0.0, 0.0, 0.0, ()))
    assert reason(p, Sensed) == "schema"
    assert reason(p, Odometry) == "schema"
    assert reason(encode(Sensed(0.0, ())), Observation) == "schema"


def test_observation_rejections():
    assert reason(forge_obs(n_rx=-1)) == "range"
    assert reason(forge_obs(n_rx=True)) == "schema"
    assert reason(forge_obs(step=0.5)) == "schema"
    assert reason(forge_obs(x=math.nan)) == "non_finite"
    assert reason(forge_obs(theta=1e7)) == "range"
    assert reason(forge_obs(bodies=7)) == "schema"
    assert reason(forge_obs(bodies=[["a02", 1.0, 2.0, 0.0, 0.0]])) == "schema"
    assert reason(forge_obs(bodies=[["A02", 1.0, 2.0, 0.0, 0.0, False]])) == "bad_id"
    assert reason(forge_obs(bodies=[["a02", 1.0, math.inf, 0.0, 0.0, False]])) == "non_finite"
    too_many = (Body("a", 0.0, 0.0, 0.0, 0.0, False),) * (wire.MAX_BODIES + 1)
    with pytest.raises(WireError) as e:
        encode(Observation(0.0, 0, 0.0, 0.0, 0.0, too_many))
    assert e.value.reason == "schema"


def test_biggest_observation_fits():
    bodies = tuple(Body("x" * 32, 1e6, -1e6, math.pi, -1e3, True) for _ in range(wire.MAX_BODIES))
    m = Observation(1e9, 2**63 - 1, -1e6, 1e6, -1e6, bodies, n_rx=2**63 - 1)
    payload = encode(m)
    assert MAX_PAYLOAD < len(payload) <= MAX_SENSED_PAYLOAD
    assert decode(payload, Observation) == m == decode(payload)
    # A receiver expecting an agent's message caps it at MAX_PAYLOAD, before unpacking.
    assert reason(payload, State) == "too_large"
    assert reason(payload, Control) == "too_large"
    assert reason(b"\x00" * (MAX_SENSED_PAYLOAD + 1), Observation) == "too_large"


def test_control_over_4096_bytes_too_large():
    # No valid Control is that big, so forge one: padding inside ages (still well-formed
    # msgpack, array depth 3). The size cap answers before any schema check.
    pad = [[0.5] * 20 for _ in range(30)]
    payload = forge_control(ages=pad)
    assert MAX_PAYLOAD < len(payload) <= MAX_SENSED_PAYLOAD
    assert reason(payload, Control) == "too_large"  # cap of the expected type, pre-unpack
    assert reason(payload) == "too_large"  # cap of the tag, once unpacked
    assert reason(forge_control(ages=pad[:10])) == "schema"  # under the cap: schema
    # The same bytes under Observation's tag are within its cap: schema, not size.
    assert reason(msgpack.packb([1, 6, 0.0, 0, 0.0, 0.0, 0.0, pad, 0])) == "schema"
    # And a payload just over the cap is too_large whatever it starts with.
    assert reason(encode(Control("a01", 0, 0, 0.0, 0.0, 0.0)) + b"\x00" * MAX_PAYLOAD,
                  Control) == "too_large"
    assert reason(b"\x00" * (MAX_PAYLOAD + 1), Control) == "too_large"


def test_largest_valid_control_is_far_below_the_cap():
    m = Control("x" * 32, 2**63 - 1, 2**63 - 1, -MAX_TIME, -1e3, 1e3, step=2**63 - 1,
                rejected=2**63 - 1, misses=2**63 - 1, ages=(math.pi,) * MAX_AGES,
                plan=(-math.pi, math.e) * MAX_PLAN)
    payload = encode(m)
    assert len(payload) < MAX_PAYLOAD
    assert decode(payload, Control) == m


# ------------------------------------------------------------------ rejections


@pytest.mark.parametrize("payload", [b"", b"\xc1", b"\xc1\x00\xff", bytes(range(0xc1, 0xc2)) * 9])
def test_random_bytes_undecodable(payload):
    assert reason(payload) == "undecodable"


def test_truncated_undecodable():
    payload = encode(STATE)
    for n in range(1, len(payload)):
        assert reason(payload[:n]) == "undecodable"


def test_extra_data_undecodable():
    assert reason(encode(STATE) + b"\x00") == "undecodable"


def test_header_claiming_2_to_32_items_undecodable():
    # array32 / map32 / str32 / bin32 headers claiming 2**32 - 1 items (the most they can).
    for head in (b"\xdd", b"\xdf", b"\xdb", b"\xc6"):
        assert reason(head + b"\xff\xff\xff\xff") == "undecodable"


def test_nesting_depth_100_undecodable():
    assert reason(b"\x91" * 100 + b"\x90") == "undecodable"
    # msgpack itself allows ~1000 levels; our own bound catches shallow abuse too.
    assert reason(msgpack.packb([1, 4, 0.0, [["a", 1, 2, 3, 4, [[[]]]]]])) == "undecodable"


@pytest.mark.parametrize("ext", [msgpack.ExtType(5, b"abc"), msgpack.ExtType(7, b""),
                                 msgpack.Timestamp(1, 0)])
def test_ext_types_undecodable(ext):
    assert reason(msgpack.packb(ext)) == "undecodable"
    assert reason(forge(x=ext)) == "undecodable"


def test_maps_bins_and_bad_utf8_undecodable():
    assert reason(forge(x={"a": 1})) == "undecodable"
    assert reason(forge(sender=b"a01")) == "undecodable"
    assert reason(b"\x92\x01\xa2\xff\xfe") == "undecodable"  # str with invalid UTF-8
    assert reason(forge(sender="a" * 200)) == "undecodable"  # beyond max_str_len


@pytest.mark.parametrize("payload", [
    msgpack.packb(5),
    msgpack.packb("state"),
    msgpack.packb([]),
    msgpack.packb([1]),
    msgpack.packb([1, 99, 0.0]),  # unknown tag
    msgpack.packb([1, "1", *RAW_STATE[2:]]),  # tag of the wrong type
    msgpack.packb([1.0, 1, *RAW_STATE[2:]]),  # version of the wrong type
    msgpack.packb(RAW_STATE[:-1]),  # arity
    msgpack.packb([*RAW_STATE, 0]),
    forge(sender=7),
    forge(x="1.0"),
    forge(x=None),
    forge(seq=1.0),
    forge(b=None),
    forge(b=0),
    msgpack.packb([1, 4, 0.0, 7]),  # bodies not an array
    msgpack.packb([1, 4, 0.0, [["a", 1.0, 2.0, 3.0, 4.0]]]),  # body arity
    msgpack.packb([1, 4, 0.0, [["a", 1.0, 2.0, 3.0, 4.0, 1]]]),  # body is_b not bool
    msgpack.packb([1, 4, 0.0, [7]]),
    msgpack.packb({}),
], ids=lambda p: p.hex()[:24])
def test_wrong_types_schema(payload):
    assert reason(payload) == "schema"


@pytest.mark.parametrize("field", ["incarnation", "seq", "x", "t", "u"])
def test_bool_is_not_a_number(field):
    assert reason(forge(**{field: True})) == "schema"
    assert reason(forge(**{field: False})) == "schema"


def test_bool_is_not_a_version():
    assert reason(msgpack.packb([True, 1, *RAW_STATE[2:]])) == "schema"


def test_expected_type_mismatch_schema():
    assert reason(encode(STATE), Control) == "schema"
    assert reason(encode(Clock(0.0, 0, 1.0, False)), State) == "schema"


@pytest.mark.parametrize("version", [0, 2, 255, -1, 2**40])
def test_unknown_version(version):
    assert reason(msgpack.packb([version, 1, *RAW_STATE[2:]])) == "version"
    # Checked before the layout: a future version may look entirely different.
    assert reason(msgpack.packb([version, 77, "anything"])) == "version"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "+inf", "-inf"])
@pytest.mark.parametrize("field", ["t", "x", "y", "theta", "u", "phi"])
def test_non_finite(field, bad):
    assert reason(forge(**{field: bad})) == "non_finite"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "+inf", "-inf"])
def test_non_finite_elsewhere(bad):
    assert reason(msgpack.packb([1, 4, 0.0, [["a", 1.0, bad, 0.0, 0.0, False]]])) == "non_finite"
    assert reason(msgpack.packb([1, 5, 0.0, 1, bad, True])) == "non_finite"
    assert reason(msgpack.packb([1, 2, "a", 0, 0, 0.0, 0.0, bad, 0, 0, 0, [], []])) == "non_finite"


@pytest.mark.parametrize("bad_id", ["", "A01", "a/b", "a*", "a$", "a b", "a01\n", "é", "a.b",
                                    "x" * 33, "**"])
def test_bad_id(bad_id):
    assert reason(forge(sender=bad_id)) == "bad_id"
    assert reason(msgpack.packb([1, 4, 0.0, [[bad_id, 1.0, 2.0, 0.0, 0.0, False]]])) == "bad_id"


def test_too_large():
    assert reason(b"\x00" * (MAX_PAYLOAD + 1), State) == "too_large"
    assert reason(b"\x00" * (MAX_SENSED_PAYLOAD + 1)) == "too_large"
    assert reason(b"\x00" * (MAX_SENSED_PAYLOAD + 1), Sensed) == "too_large"
    # Checked before unpacking: a valid prefix does not help.
    assert reason(encode(STATE) + b"\x00" * MAX_PAYLOAD, State) == "too_large"


@pytest.mark.parametrize("field,value", [
    ("x", 1e6 + 1), ("x", -1.5e6), ("y", 2e6), ("y", -(10**7)),
    ("u", 1000.5), ("u", -2e3),
    ("seq", -1), ("incarnation", -1), ("seq", 2**63), ("seq", 2**64 - 1),
    ("incarnation", 2**64 - 1), ("t", 1e13), ("theta", 1e7),
])
def test_range(field, value):
    assert reason(forge(**{field: value})) == "range"


def test_range_other_messages():
    assert reason(msgpack.packb([1, 2, "a", 0, 0, 0.0, 0.0, 1e3 + 1, 0, 0, 0, [], []])) == "range"
    assert reason(msgpack.packb([1, 5, 0.0, -1, 1.0, True])) == "range"  # clock step
    assert reason(msgpack.packb([1, 5, 0.0, 1, -1.0, True])) == "range"  # clock speed
    assert reason(msgpack.packb([1, 3, 0.0, 0.0, 0.0, 0.0, -5])) == "range"  # odom step
    assert reason(msgpack.packb([1, 4, 0.0, [["a", 1e7, 0.0, 0.0, 0.0, False]]])) == "range"


def test_range_edges_accepted():
    out = decode(forge(x=1e6, y=-1e6, u=1e3, seq=2**63 - 1, incarnation=0))
    assert out.x == 1e6 and out.seq == 2**63 - 1


def test_reason_order_schema_before_values():
    # One payload, several faults: the schema fault wins, then non-finite, id, range.
    assert reason(forge(sender=7, x=math.nan)) == "schema"
    assert reason(forge(sender="BAD", x=math.nan)) == "non_finite"
    assert reason(forge(sender="BAD", x=1e9)) == "bad_id"


@pytest.mark.parametrize("payload", [None, "text", 17, [1, 2]])
def test_decode_non_bytes_is_a_wire_error(payload):
    assert reason(payload) == "undecodable"


def test_decode_accepts_bytearray_and_memoryview():
    p = encode(STATE)
    assert decode(bytearray(p)) == STATE == decode(memoryview(p))


def test_encode_refuses_what_receivers_reject():
    for bad, why in [
        (State("A", 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False), "bad_id"),
        (State("a", 0, 0, 0.0, math.nan, 0.0, 0.0, 0.0, 0.0, False, False), "non_finite"),
        (State("a", -1, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False), "range"),
        (State("a", 0, 0, 0.0, 0.0, 0.0, 0.0, True, 0.0, False, False), "schema"),
        (State("a", 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, False), "schema"),
        (Sensed(0.0, (("a", 1.0, 2.0),)), "schema"),
        (Sensed(0.0, (Body("a", 0.0, 0.0, 0.0, 0.0, False),) * 257), "schema"),
    ]:
        with pytest.raises(WireError) as e:
            encode(bad)
        assert e.value.reason == why
    with pytest.raises(TypeError):
        encode(("not", "a", "message"))


def test_reject_reasons_and_wire_error():
    assert REJECT_REASONS == ("undecodable", "too_large", "version", "schema", "non_finite",
                              "bad_id", "range", "id_mismatch", "replay", "old_incarnation",
                              "flood", "stale")
    e = WireError("replay", "seq 3 <= 5")
    assert isinstance(e, ValueError) and str(e) == "replay: seq 3 <= 5"
    e2 = pickle.loads(pickle.dumps(e))
    assert (e2.reason, e2.detail) == ("replay", "seq 3 <= 5")


# ------------------------------------------------------------------ keys

F = "fleet-1"


def test_key_builders():
    assert wire.state_key(F, -1, 2, "a01") == "fleet-1/@v1/cell/-1/2/state/a01"
    assert wire.state_sub_key(F, 0, -3) == "fleet-1/@v1/cell/0/-3/state/*"
    assert wire.tx_key(F, 4, 5, "a01") == "fleet-1/@v1/tx/cell/4/5/state/a01"
    assert wire.tx_sub_key(F) == "fleet-1/@v1/tx/**"
    assert wire.rx_key(F, "a02", -1, 3, "a01") == "fleet-1/@v1/rx/a02/cell/-1/3/state/a01"
    assert wire.rx_sub_key(F, "a02", 0, -4) == "fleet-1/@v1/rx/a02/cell/0/-4/state/*"
    assert wire.obs_key(F, "a01") == "fleet-1/@v1/agent/a01/obs"
    assert wire.control_key(F, "a01") == "fleet-1/@v1/agent/a01/control"
    assert wire.control_sub_key(F) == "fleet-1/@v1/agent/*/control"
    assert wire.odom_key(F, "a01") == "fleet-1/@v1/agent/a01/odom"
    assert wire.sensed_key(F, "a01") == "fleet-1/@v1/agent/a01/sensed"
    assert wire.clock_key(F) == "fleet-1/@v1/world/clock"
    assert wire.summary_key(F) == "fleet-1/@v1/world/summary"
    assert wire.alive_key(F, "a_1") == "fleet-1/@v1/alive/a_1"
    assert wire.alive_sub_key(F) == "fleet-1/@v1/alive/*"
    assert wire.world_alive_key(F) == "fleet-1/@v1/world/alive"
    assert wire.state_key(F, np.int64(3), 0, "a") == "fleet-1/@v1/cell/3/0/state/a"


def test_keys_are_canonical_zenoh_and_subscriptions_match():
    zenoh = pytest.importorskip("zenoh")
    K = zenoh.KeyExpr
    pairs = [
        (wire.state_sub_key(F, -1, 2), wire.state_key(F, -1, 2, "a01")),
        (wire.tx_sub_key(F), wire.tx_key(F, -7, 0, "a01")),
        (wire.rx_sub_key(F, "a02", 3, -1), wire.rx_key(F, "a02", 3, -1, "a01")),
        (wire.alive_sub_key(F), wire.alive_key(F, "a01")),
        (wire.control_sub_key(F), wire.control_key(F, "a01")),
    ]
    for sub, pub in pairs:
        assert str(K.autocanonize(sub)) == sub and str(K.autocanonize(pub)) == pub
        assert K(sub).includes(K(pub))
    # What must NOT match: the world's token is not an agent, rx of others is private,
    # and "@v1" is verbatim (fleet/** does not reach it).
    assert not K(wire.alive_sub_key(F)).intersects(K(wire.world_alive_key(F)))
    assert not K(wire.rx_sub_key(F, "a02", 0, 0)).intersects(K(wire.rx_key(F, "a03", 0, 0, "a01")))
    assert not K(f"{F}/**").intersects(K(wire.state_key(F, 0, 0, "a01")))
    assert not K(wire.tx_sub_key(F)).intersects(K(wire.state_key(F, 0, 0, "a01")))


@pytest.mark.parametrize("bad", ["", "Fleet", "a/b", "a*", "f$", "a b", "é", "x" * 65, 3, None])
def test_bad_fleet_raises(bad):
    with pytest.raises(ValueError):
        wire.state_key(bad, 0, 0, "a01")
    with pytest.raises(ValueError):
        wire.clock_key(bad)


@pytest.mark.parametrize("bad", ["", "A", "a/b", "*", "**", "a?", "a#", "x" * 33, 7, None])
def test_bad_id_raises(bad):
    for build in (lambda i: wire.state_key(F, 0, 0, i), lambda i: wire.tx_key(F, 0, 0, i),
                  lambda i: wire.rx_key(F, i, 0, 0, "a"), lambda i: wire.rx_key(F, "a", 0, 0, i),
                  lambda i: wire.rx_sub_key(F, i, 0, 0), lambda i: wire.obs_key(F, i),
                  lambda i: wire.control_key(F, i), lambda i: wire.odom_key(F, i),
                  lambda i: wire.sensed_key(F, i), lambda i: wire.alive_key(F, i)):
        with pytest.raises(ValueError):
            build(bad)
    assert not wire.valid_id(bad)


@pytest.mark.parametrize("bad", [1.0, True, "1", None])
def test_bad_cell_index_raises(bad):
    with pytest.raises((ValueError, TypeError)):
        wire.state_key(F, bad, 0, "a01")
    for build in (lambda c: wire.rx_key(F, "a02", c, 0, "a01"),
                  lambda c: wire.rx_key(F, "a02", 0, c, "a01"),
                  lambda c: wire.rx_sub_key(F, "a02", c, 0),
                  lambda c: wire.rx_sub_key(F, "a02", 0, c)):
        with pytest.raises((ValueError, TypeError)):
            build(bad)


def test_parse_state_key_round_trip():
    for cx, cy in [(0, 0), (-1, 2), (123456, -987654)]:
        assert wire.parse_state_key(wire.state_key(F, cx, cy, "a-9_")) == (F, cx, cy, "a-9_")
    assert wire.parse_tx_key(wire.tx_key(F, -3, 4, "a01")) == (F, -3, 4, "a01")
    assert wire.parse_rx_key(wire.rx_key(F, "r1", -2, 5, "s1")) == (F, "r1", -2, 5, "s1")
    assert wire.parse_agent_key(wire.odom_key(F, "a01")) == (F, "a01", "odom")
    assert wire.parse_alive_key(wire.alive_key(F, "a01")) == (F, "a01")


@pytest.mark.parametrize("key", [
    "", "fleet", "f/@v1/cell/0/0/state", "f/@v1/cell/0/0/state/a/b", "f/@v2/cell/0/0/state/a",
    "f/v1/cell/0/0/state/a", "F/@v1/cell/0/0/state/a", "f/@v1/cell/0/0/state/A",
    "f/@v1/cell/0/0/state/*", "f/@v1/cell/x/0/state/a", "f/@v1/cell/1.5/0/state/a",
    "f/@v1/cell/-0/0/state/a", "f/@v1/cell/01/0/state/a", "f/@v1/cell/+1/0/state/a",
    "f/@v1/cell/0/0/pose/a", "f/@v1/celll/0/0/state/a", "f/@v1/cell//0/state/a",
    "f/@v1/cell/0/0/state/" + "x" * 33, "f/@v1/cell/1" + "0" * 20 + "/0/state/a",
    "f/@v1/tx/cell/0/0/state/a",
])
def test_parse_state_key_malformed(key):
    with pytest.raises(WireError) as e:
        wire.parse_state_key(key)
    assert e.value.reason == "bad_id"


def test_parse_state_key_non_str():
    with pytest.raises(WireError):
        wire.parse_state_key(None)


def test_sender_of():
    assert wire.sender_of(wire.state_key(F, 0, 1, "s1")) == "s1"
    assert wire.sender_of(wire.tx_key(F, 0, 1, "s2")) == "s2"
    assert wire.sender_of(wire.rx_key(F, "r", 0, 0, "s3")) == "s3"
    assert wire.sender_of(wire.control_key(F, "s4")) == "s4"
    for key in (wire.odom_key(F, "a"), wire.clock_key(F), wire.alive_key(F, "a"), "x", None):
        with pytest.raises(WireError):
            wire.sender_of(key)


def test_rx_and_obs_keys():
    key = wire.rx_key(F, "a02", 7, -8, "a01")
    assert key == "fleet-1/@v1/rx/a02/cell/7/-8/state/a01"
    assert wire.rx_sub_key(F, "a02", 7, -8) == "fleet-1/@v1/rx/a02/cell/7/-8/state/*"
    assert (wire.rx_key(F, "r", np.int64(-1), np.int32(2), "s")
            == "fleet-1/@v1/rx/r/cell/-1/2/state/s")
    for cx, cy in [(0, 0), (-1, 2), (123456, -987654)]:
        k = wire.rx_key(F, "r-1", cx, cy, "s_2")
        assert wire.parse_rx_key(k) == (F, "r-1", cx, cy, "s_2")
        parsed = wire.parse_rx_key(k)
        assert all(type(c) is int for c in parsed[2:4])
        assert wire.rx_key(*parsed) == k
        assert wire.sender_of(k) == "s_2"
    assert wire.obs_key(F, "a01") == "fleet-1/@v1/agent/a01/obs"
    assert wire.parse_agent_key(wire.obs_key(F, "a01")) == (F, "a01", "obs")
    assert wire.parse_agent_key(wire.sensed_key(F, "a01")) == (F, "a01", "sensed")
    assert wire.parse_agent_key(wire.control_key(F, "a01")) == (F, "a01", "control")
    # The world sends the Observation: its key names no sender.
    with pytest.raises(WireError) as e:
        wire.sender_of(wire.obs_key(F, "a01"))
    assert e.value.reason == "bad_id"


@pytest.mark.parametrize("key", [
    "f/@v1/rx/a02/state/a01",  # the old, cell-less layout
    "f/@v1/rx/a02/cell/0/0/state", "f/@v1/rx/a02/cell/0/0/state/a01/x",
    "f/@v1/rx/a02/cell/0/0/state/*", "f/@v1/rx/*/cell/0/0/state/a01",
    "f/@v1/rx/A02/cell/0/0/state/a01", "f/@v1/rx/a02/cell/0/0/state/A01",
    "f/@v1/rx/a02/cell/-0/0/state/a01", "f/@v1/rx/a02/cell/0/01/state/a01",
    "f/@v1/rx/a02/cell/+1/0/state/a01", "f/@v1/rx/a02/cell/x/0/state/a01",
    "f/@v1/rx/a02/cell//0/state/a01", "f/@v1/rx/a02/cells/0/0/state/a01",
    "f/@v1/rx/a02/cell/0/0/pose/a01", "f/@v1/tx/a02/cell/0/0/state/a01",
    "f/@v2/rx/a02/cell/0/0/state/a01", "F/@v1/rx/a02/cell/0/0/state/a01",
    "f/@v1/rx/a02/cell/0/0/state/" + "x" * 33,
])
def test_parse_rx_key_malformed(key):
    with pytest.raises(WireError) as e:
        wire.parse_rx_key(key)
    assert e.value.reason == "bad_id"
    with pytest.raises(WireError) as e:
        wire.sender_of(key)
    assert e.value.reason == "bad_id"


@pytest.mark.parametrize("key", ["f/@v1/agent/a01/obss", "f/@v1/agent/a01/Obs",
                                 "f/@v1/agent/A01/obs", "f/@v1/agent/a01/obs/x"])
def test_parse_agent_key_malformed(key):
    with pytest.raises(WireError) as e:
        wire.parse_agent_key(key)
    assert e.value.reason == "bad_id"


def test_rx_and_obs_keys_canonical_zenoh_and_subscriptions_match():
    zenoh = pytest.importorskip("zenoh")
    K = zenoh.KeyExpr
    mine = wire.rx_key(F, "a02", 3, -1, "a01")
    my_sub = wire.rx_sub_key(F, "a02", 3, -1)
    for k in (mine, my_sub, wire.obs_key(F, "a02")):
        assert str(K.autocanonize(k)) == k
    assert K(my_sub).includes(K(mine)) and K(my_sub).intersects(K(mine))
    # Another receiver's delivery, even from my cell and sender, is not mine.
    assert not K(my_sub).intersects(K(wire.rx_key(F, "a03", 3, -1, "a01")))
    # A neighbouring cell's subscription does not match (nor does any other cell's).
    for cx, cy in [(2, -1), (4, -1), (3, 0), (3, -2), (2, -2), (4, 0), (-3, 1), (30, -1)]:
        assert not K(wire.rx_sub_key(F, "a02", cx, cy)).intersects(K(mine))
    # Of the 9 subscriptions of my 3×3 block, exactly the sender's cell matches.
    subs = [wire.rx_sub_key(F, "a02", cx, cy) for cx, cy in wire.cells_around(2, 0)]
    assert [K(s).intersects(K(mine)) for s in subs].count(True) == 1
    assert K(subs[wire.cells_around(2, 0).index((3, -1))]).includes(K(mine))
    # rx traffic is neither tx traffic nor field-mode state; obs is neither control nor rx.
    assert not K(wire.tx_sub_key(F)).intersects(K(mine))
    assert not K(wire.state_sub_key(F, 3, -1)).intersects(K(mine))
    assert not K(wire.control_sub_key(F)).intersects(K(wire.obs_key(F, "a02")))
    assert not K(my_sub).intersects(K(wire.obs_key(F, "a02")))
    assert not K(f"{F}/**").intersects(K(mine))
    assert K(f"{F}/@v1/**").intersects(K(mine)) and K(f"{F}/@v1/**").intersects(K(my_sub))


def test_cell_of():
    assert wire.cell_of(0.0, 0.0, 1.25) == (0, 0)
    assert wire.cell_of(0.5, -0.5, 1.25) == (0, -1)
    assert wire.cell_of(1.25, -1.25, 1.25) == (1, -1)
    assert wire.cell_of(-0.0, 2.6, 1.25) == (0, 2)
    assert all(type(c) is int for c in wire.cell_of(3.3, -7.7, 2.0))
    for args in [(math.nan, 0.0, 1.0), (0.0, math.inf, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)]:
        with pytest.raises(ValueError):
            wire.cell_of(*args)


def test_cells_around():
    cells = wire.cells_around(2, -3)
    assert len(cells) == 9 == len(set(cells))
    assert (2, -3) in cells
    offsets = {(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)}
    assert {(cx - 2, cy + 3) for cx, cy in cells} == offsets


def test_neighbourhood_covers_range():
    # With cells of side >= R_c, any point within R_c of an agent is in one of its 9 cells.
    rng = np.random.default_rng(0)
    cell = 1.25
    for _ in range(2000):
        x, y = rng.uniform(-20, 20, 2)
        a = rng.uniform(0, 2 * math.pi)
        r = rng.uniform(0, cell)
        around = wire.cells_around(*wire.cell_of(x, y, cell))
        assert wire.cell_of(x + r * math.cos(a), y + r * math.sin(a), cell) in around


# ------------------------------------------------------------------ receiver side


def test_seq_filter():
    f = SeqFilter()
    assert f.accept("a", 10, 0) is None
    assert f.accept("a", 10, 1) is None
    assert f.accept("a", 10, 1) == "replay"  # replay
    assert f.accept("a", 10, 5) is None
    assert f.accept("a", 10, 3) == "replay"  # out of order (jitter): superseded
    assert f.accept("a", 11, 0) is None  # restarted process: new incarnation resets
    assert f.accept("a", 11, 1) is None
    assert f.accept("a", 10, 99) == "old_incarnation"
    assert f.accept("b", 10, 0) is None  # senders are independent
    assert f.last("a") == (11, 1)
    f.forget("a")
    assert f.last("a") is None and f.accept("a", 1, 0) is None


def test_seq_filter_bounded_memory_evicts_least_recent():
    f = SeqFilter(max_senders=3)
    for s in "abc":
        f.accept(s, 0, 0)
    f.accept("a", 0, 1)  # a is now the most recent
    f.accept("d", 0, 0)  # evicts b
    assert len(f) == 3 and f.last("b") is None and f.last("a") == (0, 1)
    for i in range(10_000):
        f.accept(f"s{i}", 0, 0)
    assert len(f) == 3
    with pytest.raises(ValueError):
        SeqFilter(0)


def test_rate_limiter_flood():
    rl = RateLimiter(rate=10.0, burst=5.0)
    assert [rl.allow("a", 0.0) for _ in range(7)] == [True] * 5 + [False] * 2
    assert rl.allow("b", 0.0)  # per key
    assert not rl.allow("a", 0.05)  # half a token
    assert rl.allow("a", 0.1)  # refilled one
    assert not rl.allow("a", 0.1)
    assert [rl.allow("a", 100.0) for _ in range(6)] == [True] * 5 + [False]  # capped at burst
    assert not rl.allow("a", 50.0)  # a clock going backwards refills nothing


def test_rate_limiter_sustained_rate():
    rl = RateLimiter(rate=20.0, burst=2.0)
    ok = sum(rl.allow("a", k * 0.001) for k in range(10_000))  # 1 kHz for 10 s
    assert 200 <= ok <= 203


def test_rate_limiter_bounded_memory():
    rl = RateLimiter(max_keys=8)
    for i in range(1000):
        rl.allow(i, 0.0)
    assert len(rl._buckets) == 8
    with pytest.raises(ValueError):
        RateLimiter(rate=0)


def test_reject_counter():
    c = RejectCounter()
    assert c.total == 0 and set(c.as_dict()) == set(REJECT_REASONS)
    c.count("replay")
    c.count("replay")
    c.count("non_finite", 3)
    assert c.get("replay") == 2 and c["non_finite"] == 3 and c.total == 5
    assert c.as_dict()["flood"] == 0
    other = RejectCounter()
    other.count("flood")
    c.merge(other)
    assert c.total == 6
    with pytest.raises(ValueError):
        c.count("bogus")


def test_gate_pipeline():
    g = Gate(State, rate=10.0, burst=3.0)
    key = wire.rx_key(F, "r", 0, 0, "a01")

    def st(seq, sender="a01"):
        return encode(State(sender, 1, seq, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False))

    assert g.admit(key, st(1), 0.0) == decode(st(1))
    assert g.admit(key, st(1), 0.0) is None and g.last_reason == "replay"
    assert g.admit(key, st(2, sender="a02"), 0.0) is None and g.last_reason == "id_mismatch"
    assert g.admit(key, st(3), 0.0) is None and g.last_reason == "flood"
    assert g.admit(key, b"\xc1", 1.0) is None and g.last_reason == "undecodable"
    assert g.admit("bogus/key", st(4), 1.0) is None and g.last_reason == "bad_id"
    assert g.admit(key, st(4), 1.0) is not None and g.last_reason is None
    assert g.admit(key, encode(Control("a01", 1, 9, 0.0, 0.0, 0.0)), 2.0) is None
    assert g.last_reason == "schema"
    assert g.rejects.total == 6
    assert g.rejects.as_dict()["flood"] == 1
