"""Fuzzing ``decode``: whatever arrives, it returns a message or raises WireError.

Three generators: raw bytes, structured msgpack (nested arrays, maps, ints,
floats, strings, bins), and mutations of valid payloads (which reach the deep
validation paths random bytes rarely get to). Each has a fast variant (300
examples) and a ``slow`` one (10 000). Plus round-trip properties.
"""

from __future__ import annotations

import copy
import math

import hypothesis
import msgpack
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from protocol import wire
from protocol.wire import (
    MAX_AGES,
    MAX_PAYLOAD,
    MAX_SENSED_PAYLOAD,
    REJECT_REASONS,
    Body,
    Clock,
    Control,
    Observation,
    Odometry,
    Sensed,
    State,
    WireError,
    decode,
    encode,
)

FAST = settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=10_000, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

MESSAGE_TYPES = (State, Control, Odometry, Sensed, Clock, Observation)


def check(payload, expected=None) -> None:
    """The property: a valid message (that re-encodes) or a WireError with a known reason."""
    try:
        msg = decode(payload, expected)
    except WireError as e:
        assert e.reason in REJECT_REASONS
        return
    assert isinstance(msg, MESSAGE_TYPES)
    if expected is not None:
        assert type(msg) is expected
    # Anything a receiver accepts, a sender could have produced.
    assert decode(encode(msg)) == msg


# ------------------------------------------------------------------ strategies

scalars = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=40)
           | st.binary(max_size=8) | st.sampled_from(["a01", "b-1", "x_y", "", "A"]))
# Values that sit right on a validation boundary.
edge_values = st.sampled_from([math.nan, math.inf, -math.inf, 1e6, 1e6 + 1, -1e7, 1e3 + 0.5, -1,
                               0, 2**63 - 1, 2**63, True, False, 1.0, "a" * 32, "a" * 33, "A",
                               -0.0, -1e-300, 1e12, math.nextafter(1e12, math.inf), [],
                               [1.0] * MAX_AGES, [1.0] * (MAX_AGES + 1)])
trees = st.recursive(
    scalars,
    lambda kids: st.lists(kids, max_size=8)
    | st.dictionaries(st.text(max_size=4) | st.integers(-(2**63), 2**64 - 1), kids, max_size=3),
    max_leaves=40,
)


def near_valid_array(draw) -> list:
    """A message-shaped array: right version and tag, fields from the scalar pool."""
    tag = draw(st.integers(0, 7))
    n = draw(st.integers(0, 13))
    fields = draw(st.lists(scalars | st.lists(st.lists(scalars, max_size=7), max_size=4),
                           min_size=n, max_size=n))
    return [draw(st.sampled_from([1, 1, 1, 0, 2])), tag, *fields]


near_valid = st.composite(near_valid_array)()

finite = st.floats(allow_nan=False, allow_infinity=False)
# The id grammar [a-z0-9_-]{1,32}, drawn as text over that alphabet: st.from_regex
# was a third of the fuzzers' time (its filter and cache), for the same language.
ids = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-", min_size=1, max_size=32)
states = st.builds(
    State,
    sender=ids,
    incarnation=st.integers(0, 2**63 - 1),
    seq=st.integers(0, 2**63 - 1),
    t=st.floats(-1e12, 1e12),
    x=st.floats(-1e6, 1e6),
    y=st.floats(-1e6, 1e6),
    theta=st.floats(-1e6, 1e6),
    u=st.floats(-1e3, 1e3),
    phi=st.floats(-1e6, 1e6),
    b=st.booleans(),
    mu=st.booleans(),
    nc=st.booleans(),
    jam=st.booleans(),
    b_silent=st.booleans(),
)
bodies = st.builds(Body, ids, st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
                   st.floats(-1e3, 1e3), st.booleans())
uints = st.integers(0, 2**63 - 1)
# Ages: floats or ints in [0, 1e12], any count up to MAX_AGES (both ends drawn often).
age_lists = st.one_of(
    st.lists(st.floats(0, 1e12) | st.integers(0, 10**12), max_size=MAX_AGES),
    st.lists(st.sampled_from([0.0, -0.0, 1e12, 0.04, 0]), min_size=MAX_AGES, max_size=MAX_AGES),
).map(tuple)
controls = st.builds(Control, ids, uints, uints, st.floats(-1e12, 1e12), st.floats(-1e3, 1e3),
                     st.floats(-1e3, 1e3), step=uints, rejected=uints, misses=uints,
                     ages=age_lists)
observations = st.builds(Observation, st.floats(-1e12, 1e12), uints, st.floats(-1e6, 1e6),
                         st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
                         st.lists(bodies, max_size=20).map(tuple), n_rx=uints)
messages = st.one_of(
    states,
    st.builds(Control, ids, uints, uints, st.floats(-1e12, 1e12), st.floats(-1e3, 1e3),
              st.floats(-1e3, 1e3)),
    controls,
    st.builds(Odometry, st.floats(-1e12, 1e12), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
              st.floats(-1e6, 1e6), st.integers(0, 2**63 - 1)),
    st.builds(Sensed, st.floats(-1e12, 1e12), st.lists(bodies, max_size=20).map(tuple)),
    st.builds(Clock, st.floats(-1e12, 1e12), st.integers(0, 2**63 - 1), st.floats(0, 1e6),
              st.booleans()),
    observations,
)


@st.composite
def mutated(draw) -> bytes:
    """A valid payload with a few bytes overwritten, inserted or cut."""
    data = bytearray(encode(draw(messages)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["set", "insert", "delete", "truncate"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "set" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=9))
        elif op == "delete" and data:
            del data[i]
        elif op == "truncate":
            del data[i:]
    return bytes(data)


@st.composite
def field_swapped(draw) -> list:
    """A valid message's array with one or two elements replaced by arbitrary values:
    right arity, so it reaches the type, finiteness, id and range checks, including
    inside the nested arrays (a Sensed or Observation body, a Control's ages)."""
    raw = _to_lists(msgpack.unpackb(encode(draw(messages))))
    for _ in range(draw(st.integers(1, 2))):
        # Every array the message holds: itself, its bodies / ages arrays, each body.
        targets = [raw]
        for field in raw[2:]:
            if isinstance(field, list):
                targets.append(field)
                targets.extend(b for b in field if isinstance(b, list))
        target = draw(st.sampled_from([t for t in targets if t]))
        # A copy: edge_values hands out the same list objects every time, and a second
        # swap may land inside the one the first put in. Mutating the shared constant
        # changed what later draws produced (hypothesis: FlakyStrategyDefinition).
        value = copy.deepcopy(draw(edge_values | scalars | trees))
        target[draw(st.integers(0, len(target) - 1))] = value
    return raw


def _to_lists(x):
    return [_to_lists(v) for v in x] if isinstance(x, (list, tuple)) else x


def packed(tree) -> bytes:
    try:
        return msgpack.packb(tree, use_bin_type=True)
    except ValueError:
        # msgpack's packer refuses trees past its own recursion limit: such a
        # payload cannot be sent, so there is nothing to decode. (Deep payloads
        # are fuzzed as raw bytes by the other tests.)
        hypothesis.reject()


# ------------------------------------------------------------------ raw bytes


@FAST
@given(st.binary(max_size=8192), st.sampled_from((None, *MESSAGE_TYPES)))
@example(b"\xdd\xff\xff\xff\xff", None)
@example(b"\x91" * 2000 + b"\x90", None)
@example(b"\xc7\x00\x05", None)  # ext8 of length 0
def test_fuzz_bytes_fast(payload, expected):
    check(payload, expected)


@pytest.mark.slow
@SLOW
@given(st.binary(max_size=8192), st.sampled_from((None, *MESSAGE_TYPES)))
def test_fuzz_bytes_slow(payload, expected):
    check(payload, expected)


# ------------------------------------------------------------------ structured


@FAST
@given(trees | near_valid | field_swapped())
def test_fuzz_structured_fast(tree):
    check(packed(tree))


# 4000, not 10 000: this strategy costs about 5 ms an example, and `make test` has to
# stay under 10 minutes on the slower machines (docs/benchmarks.md, 2026-12-19). The
# raw-bytes fuzzer keeps 10 000.
@pytest.mark.slow
@settings(SLOW, max_examples=4000)
@given(trees | near_valid | field_swapped())
def test_fuzz_structured_slow(tree):
    check(packed(tree))


@FAST
@given(mutated())
def test_fuzz_mutated_fast(payload):
    check(payload)


# 5000: about 3 ms an example, and `make test` read 489-574 s on this machine in one
# evening (CI: 587 s of its 600). The raw-bytes fuzzer keeps 10 000.
@pytest.mark.slow
@settings(SLOW, max_examples=5000)
@given(mutated())
def test_fuzz_mutated_slow(payload):
    check(payload)


# ------------------------------------------------------------------ round trips


@FAST
@given(states)
def test_state_round_trip(msg):
    payload = encode(msg)
    assert len(payload) <= MAX_PAYLOAD
    assert decode(payload, State) == msg


@FAST
@given(messages)
def test_every_message_round_trips(msg):
    assert decode(encode(msg)) == msg


@FAST
@given(states, st.sampled_from(["x", "y", "t", "theta", "u", "phi"]),
       st.sampled_from([math.nan, math.inf, -math.inf]))
def test_any_non_finite_field_rejected(msg, field, bad):
    raw = list(msgpack.unpackb(encode(msg)))
    raw[2 + list(wire.State.__dataclass_fields__).index(field)] = bad
    with pytest.raises(WireError) as e:
        decode(msgpack.packb(raw))
    assert e.value.reason == "non_finite"


@FAST
@given(controls)
def test_control_round_trip(msg):
    payload = encode(msg)
    assert len(payload) <= MAX_PAYLOAD
    out = decode(payload, Control)
    assert out == msg
    assert type(out.ages) is tuple and len(out.ages) == len(msg.ages) <= MAX_AGES
    assert all(type(a) is float for a in out.ages)


@FAST
@given(observations)
def test_observation_round_trip(msg):
    payload = encode(msg)
    assert len(payload) <= MAX_SENSED_PAYLOAD
    out = decode(payload, Observation)
    assert out == msg and all(type(b) is Body for b in out.bodies)


def _with_field(msg, field: str, value) -> bytes:
    raw = list(msgpack.unpackb(encode(msg)))
    raw[2 + list(type(msg).__dataclass_fields__).index(field)] = value
    return msgpack.packb(raw)


def _reason(payload) -> str:
    with pytest.raises(WireError) as e:
        decode(payload)
    return e.value.reason


@FAST
@given(st.one_of(
    st.tuples(controls, st.sampled_from(["t", "u", "omega"])),
    st.tuples(observations, st.sampled_from(["t", "x", "y", "theta"])),
), st.sampled_from([math.nan, math.inf, -math.inf]))
def test_any_non_finite_field_of_control_or_observation_rejected(msg_field, bad):
    msg, field = msg_field
    assert _reason(_with_field(msg, field, bad)) == "non_finite"


@FAST
@given(controls, st.data())
def test_any_bad_age_rejected(msg, data):
    ages = list(msg.ages[: MAX_AGES - 1])  # room for the bad one
    i = data.draw(st.integers(0, len(ages)))
    bad, why = data.draw(st.sampled_from([
        (math.nan, "non_finite"), (math.inf, "non_finite"), (-math.inf, "non_finite"),
        (-1e-300, "range"), (-1.0, "range"), (-5, "range"), (1e12 * (1 + 2**-40), "range"),
        (True, "schema"), (False, "schema"), (None, "schema"), ("0.5", "schema"),
    ]))
    ages.insert(i, bad)
    assert len(ages) <= MAX_AGES
    assert _reason(_with_field(msg, "ages", ages)) == why


@FAST
@given(controls, st.integers(1, 3 * MAX_AGES))
def test_too_many_ages_rejected(msg, extra):
    ages = [*msg.ages, *([0.5] * (MAX_AGES + extra - len(msg.ages)))]
    assert len(ages) > MAX_AGES
    # Up to 256 elements the unpacker accepts the array and the schema refuses it;
    # beyond that msgpack's own max_array_len bound answers first.
    expected = "schema" if len(ages) <= wire.MAX_BODIES else "undecodable"
    assert _reason(_with_field(msg, "ages", ages)) == expected
