"""protocol._fast, the compiled searches, give the pure-Python reference's results bit
for bit: the guard, the pincer escape's plan, the plan's clearance of one move, the
squeeze's max-min, the field's neighbour terms, the guard's view of reversals and the
speed law's pass over the neighbours, on random inputs and on inputs built to tie; and
whole simulations are identical on either kernel. The simulations are chaotic (a
last-bit change once changed outcomes in multi-host tests), so "close" would not do.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import protocol.decision as dec
from protocol.params import Params

pytestmark = pytest.mark.skipif(dec._fast is None, reason="protocol._fast was not built")

P = Params()


def _bits(v):
    """A result as bytes: floats by their bits (so -0.0 != 0.0, and NaN == NaN)."""
    if isinstance(v, float | int) and not isinstance(v, bool):
        return struct.pack("<d", float(v))
    if isinstance(v, tuple):
        return tuple(_bits(x) for x in v)
    return v


def _outcome(fn, *args):
    try:
        return _bits(fn(*args))
    except ZeroDivisionError:
        return "ZeroDivisionError"


def test_the_built_module_is_of_the_source_there_is():
    import hashlib
    from pathlib import Path

    src = Path(dec.__file__).with_name("_fast.c")
    if not src.is_file():
        pytest.skip("installed without its source")
    assert dec._fast.SOURCE_SHA256 == hashlib.sha256(src.read_bytes()).hexdigest(), (
        "protocol._fast was built from another protocol/_fast.c: run `make install`")


def test_set_kernel_names_what_is_wrong(monkeypatch):
    with pytest.raises(ValueError, match="'fortran' is not one of c, python"):
        dec.set_kernel("fortran")
    assert dec.kernel() == "c"
    monkeypatch.setitem(dec._KERNEL, "c", None)
    with pytest.raises(ValueError, match="'c' was not built at install"):
        dec.set_kernel("c")
    dec.set_kernel("python")
    try:
        assert dec.kernel() == "python"
        assert dec._guard_search is dec._guard
        assert dec._max_min_search is dec._max_min_split
        assert dec._speed_terms is dec._speed_terms_py
    finally:
        monkeypatch.undo()
        dec.set_kernel("c")
    assert dec._escape_search is dec._fast.escape_plan
    assert dec._speed_terms is dec._fast.speed_terms


# --- neighbours as decide builds them: (rx, ry, d, d_eff, vx, vy, heavy, is_b, s) ---

_coord = st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.0, -0.0, 0.5, -0.5, 1.0, 0.3]))
_vel = st.one_of(st.floats(-1.5, 1.5), st.sampled_from([0.0, 0.5, -0.5, 1e-7]))


@st.composite
def _geo_item(draw):
    rx = draw(_coord)
    ry = draw(_coord)
    d = math.sqrt(rx * rx + ry * ry)
    is_b = draw(st.booleans())
    return (rx, ry, d, d - 0.05, draw(_vel), draw(_vel), is_b or draw(st.booleans()), is_b,
            0.5)


@st.composite
def _geo(draw):
    items = draw(st.lists(_geo_item(), max_size=20))
    if items and draw(st.booleans()):
        items.append(items[draw(st.integers(0, len(items) - 1))])  # a duplicate: ties
    return items


_u = st.one_of(st.floats(-P.u_max, P.u_max),
               st.sampled_from([-P.u_max, -0.5 * P.u_max, 0.0, -0.0, 0.5 * P.u_max, P.u_max]))
_omega = st.one_of(st.floats(-P.omega_max, P.omega_max),
                   st.sampled_from([-P.omega_max, -0.5 * P.omega_max, 0.0,
                                    0.5 * P.omega_max, P.omega_max]))
_theta = st.one_of(st.floats(-4.0, 4.0), st.sampled_from([0.0, math.pi, -math.pi, 1.5]))


@settings(max_examples=1500, deadline=None)
@given(theta=_theta, u=_u, omega=_omega, geo=_geo(),
       margin=st.sampled_from([0.0, 0.05, 0.1]),
       period=st.sampled_from([0.01, 0.05, 0.1, 0.5]),
       horizon=st.sampled_from([0.2, 0.4, 0.8, 0.05]),
       limits=st.sampled_from([(P.u_max, P.omega_max), (0.5, 2.0), (1.0, 10.0)]))
def test_guard_is_the_reference_bit_for_bit(theta, u, omega, geo, margin, period, horizon,
                                            limits):
    params = P if limits == (P.u_max, P.omega_max) else Params(u_max=limits[0],
                                                                 omega_max=limits[1])
    args = (theta, u, omega, geo, params, margin, period, horizon)
    before = list(geo)
    ref = _outcome(dec._guard, *args)
    assert geo == before  # neither search reorders its caller's list
    assert _outcome(dec._guard_c, *args) == ref
    assert geo == before


@settings(max_examples=1000, deadline=None)
@given(geo=_geo(), theta=_theta, d_m=st.sampled_from([0.3, 0.8, 0.85, 0.9]),
       horizon=st.sampled_from([0.0, 1.0, 3.0, 5.0]),
       limits=st.sampled_from([(1.0, 10.0), (0.5, 2.0), (0.25, 3.0)]),
       seed=st.one_of(st.none(), st.tuples(st.integers(0, 35), st.sampled_from([1.0, 0.5])),
                      st.tuples(st.floats(-7.0, 7.0), st.floats(0.0, 1.0))),
       goal=st.one_of(st.just(None), st.integers(0, 35), st.floats(-4.0, 4.0)))
def test_escape_plan_is_the_reference_bit_for_bit(geo, theta, d_m, horizon, limits, seed,
                                                  goal):
    u_max, omega_max = limits
    if seed is not None and isinstance(seed[0], int):
        # a grid direction at a grid speed: the warm start is taken
        seed = (dec._GRID36[seed[0]][0], seed[1] * u_max)
    # the way to the goal: none (at it), along a grid direction (square to the grid's
    # perpendicular ones: the sign of a rounding decides), any
    if goal is None:
        g = (0.0, 0.0)
    elif isinstance(goal, int):
        g = dec._GRID36[goal][1:]
    else:
        g = (math.cos(goal), math.sin(goal))
    args = (geo, theta, u_max, omega_max, d_m, horizon)
    ref = _outcome(dec._escape_plan, *args, seed, *g)
    assert _outcome(dec._fast.escape_plan, *args, seed, *g) == ref
    # and warm-started from its own answer, as decide does the next period
    nxt = dec._escape_plan(*args, seed, *g)
    assert _outcome(dec._fast.escape_plan, *args, nxt, *g) == _outcome(dec._escape_plan, *args,
                                                                        nxt, *g)


@settings(max_examples=800, deadline=None)
@given(geo=_geo(), turn=st.floats(0.0, 2.0), a=_theta, sp=st.sampled_from([1.0, 0.5, 0.0]),
       u_max=st.sampled_from([1.0, 0.5, 0.25]), d_m=st.sampled_from([0.3, 0.8, 0.9]),
       horizon=st.sampled_from([0.0, 1.0, 3.0, 5.0]))
def test_plan_clearance_is_the_reference_bit_for_bit(geo, turn, a, sp, u_max, d_m, horizon):
    args = (geo, turn, sp * u_max * math.cos(a), sp * u_max * math.sin(a), u_max, d_m,
            horizon)
    assert _outcome(dec._fast.plan_clearance, *args) == _outcome(dec._plan_clearance_py,
                                                                  *args)


@settings(max_examples=1500, deadline=None)
@given(geo=_geo(), v=st.tuples(_vel, _vel), d_r=st.sampled_from([P.d_r, 0.0, 0.9]),
       d_c=st.sampled_from([P.d_c, 3.0, 0.5]), k_b=st.sampled_from([P.k_b, 1.0, 0.0]),
       swirl=st.one_of(st.sampled_from([0.0, P.swirl, -0.0]), st.floats(-3.2, 3.2)))
def test_the_field_s_neighbour_terms_are_the_reference_bit_for_bit(geo, v, d_r, d_c, k_b,
                                                                   swirl):
    from protocol.fields import AgentBump

    if d_c <= d_r:
        d_c = d_r + 0.5
    bump = AgentBump(d_r, d_c)
    args = (geo, *v, d_r, d_c, bump.a, bump.b, bump.c, bump.e, k_b, swirl)
    ref = _outcome(dec._repulsion_py, *args)
    assert _outcome(dec._fast.repulsion, *args) == ref


@st.composite
def _reversals(draw):
    """neighbours, their geo items and last period's velocities (dec.Memory.vel), some
    of them reversed, some ids new, some class-B"""
    geo = draw(st.lists(_geo_item(), max_size=12))
    ids = [f"a{draw(st.integers(0, 14)):02d}" for _ in geo]  # (repeats: the last wins)
    nbs = [(nid,) for nid in ids]
    prev = {}
    for nid, item in zip(ids, geo, strict=True):
        kind = draw(st.sampled_from(["none", "same", "reversed", "free", "zero"]))
        if nid in prev and draw(st.booleans()):
            continue
        v = {"same": (item[4], item[5]), "reversed": (-item[4] * 0.7, -item[5] * 1.3),
             "free": (draw(_vel), draw(_vel)), "zero": (0.0, -0.0)}.get(kind)
        if v is not None:
            prev[nid] = (*item[:4], *v, *item[6:])
        elif draw(st.booleans()):
            prev[nid] = None  # (prev.get's None: as if absent)
    if draw(st.booleans()):
        prev["gone"] = (0.0,) * 4 + (1.0, 1.0, False, False, 0.5)
    return nbs, geo, prev


@settings(max_examples=1000, deadline=None)
@given(case=_reversals())
def test_the_guard_s_view_of_reversals_is_the_reference_bit_for_bit(case):
    nbs, geo, prev = case
    before = list(geo)
    mem = dec.Memory()
    mem.vel = dict(prev)
    ref = dec._unreversed(nbs, geo, mem)
    out, vel = dec._fast.unreversed(nbs, geo, dict(prev))
    assert geo == before
    assert (out is geo) == (ref is geo)  # the caller's list itself when nothing reversed
    assert [_bits(tuple(x)) for x in out] == [_bits(tuple(x)) for x in ref]
    assert {k: _bits(v) for k, v in vel.items()} == {k: _bits(v) for k, v in mem.vel.items()}


_values = st.one_of(st.floats(-1.0, 1.0),
                    st.sampled_from([1.0, -1.0, 0.0, -0.0, 0.5, -0.5, 0.25, 0.1, 0.2, 0.3,
                                     1 / 3, -1 / 3]))
_weights = st.one_of(st.floats(0.05, 20.0),
                     st.sampled_from([1.0, 2.0, 3.0, 0.5, 0.05, 20.0, 1e-9, 0.0]))
_pairs = st.lists(st.tuples(_values, _weights), max_size=12)
_wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True), _values)
_wild_pairs = st.lists(st.tuples(_wild, st.one_of(_weights, _wild)), max_size=6)


@settings(max_examples=1500, deadline=None)
@given(ups=_pairs, los=_pairs,
       ends=st.sampled_from([(-1.0, 1.0), (-0.5, 0.75), (-1.0, -1.0), (0.5, -0.5)]))
def test_max_min_is_the_reference_bit_for_bit(ups, los, ends):
    ref = _outcome(dec._max_min_split, ups, los, *ends)
    assert _outcome(dec._fast.max_min, ups, los, *ends) == ref


@settings(max_examples=800, deadline=None)
@given(ups=_wild_pairs, los=_wild_pairs,
       ends=st.sampled_from([(-1.0, 1.0), (-math.inf, math.inf), (math.nan, 1.0)]))
def test_max_min_matches_the_reference_on_values_that_are_not_numbers(ups, los, ends):
    ref = _outcome(dec._max_min_split, ups, los, *ends)
    assert _outcome(dec._fast.max_min, ups, los, *ends) == ref


# --- decide()'s pass over the neighbours: the speed law's bounds (24), (25) -------------

_ids = st.sampled_from(["a01", "a02", "a10", "b01", "b02", "a1", "Z", "a01"])


@st.composite
def _neighbour(draw):
    is_b = draw(st.booleans())
    silent = is_b and draw(st.booleans())
    u = draw(st.one_of(_vel, st.sampled_from([0.0, 0.005, -0.005, 0.01])))
    return dec.Neighbour(
        draw(_ids), draw(_coord), draw(_coord), draw(_theta), u,
        draw(st.sampled_from([0.0, 0.05, 0.1, 0.6, 1])), is_b, draw(st.booleans()),
        draw(st.booleans()), draw(st.sampled_from([0.1, 0.5, 1.0, 0.0, 1])),
        draw(st.sampled_from([0.0, 0.03, 0.2])), draw(st.booleans()), silent,
        draw(st.booleans()), draw(st.booleans()))


@st.composite
def _terms_case(draw):
    nbs = draw(st.lists(_neighbour(), max_size=14))
    at_origin = draw(st.booleans())
    for _ in range(draw(st.integers(0, 3)) if nbs else 0):
        nb = nbs[draw(st.integers(0, len(nbs) - 1))]
        # ties: a duplicate, or (about an agent at the origin) a neighbour as far away
        # elsewhere, its mirror image or its coordinates swapped
        way = draw(st.sampled_from(["same", "mirror", "swap"] if at_origin else ["same"]))
        nbs.append(nb if way == "same" else nb._replace(x=-nb.x) if way == "mirror"
                   else nb._replace(x=nb.y, y=nb.x))
    d_m = draw(st.sampled_from([P.d_m, 0.3, 0.5]))
    d_c = d_m + draw(st.sampled_from([P.d_c - P.d_m, 0.2, 1.0]))
    d_eps = d_m + draw(st.sampled_from([P.d_r - P.epsilon - P.d_m, 0.05, 0.6]))
    u_max = draw(st.sampled_from([P.u_max, 0.5, 1]))
    goal = (draw(_coord), draw(_coord))
    theta = draw(_theta)
    band = draw(st.one_of(st.none(), st.sets(_ids, max_size=4)))
    hyst = 0.0 if band is None else draw(st.sampled_from([0.05, 0.2]))
    tracks = draw(st.one_of(st.none(), st.just({}), st.just({"b01": (0.0,) * 5, "x": None})))
    at = (0.0, 0.0) if at_origin else (draw(_coord), draw(_coord))
    return (nbs, *at, math.cos(theta), math.sin(theta), *goal, d_m,
            d_c, d_eps, u_max, draw(st.sampled_from([P.epsilon_i, 0.3, 1.0])),
            draw(st.sampled_from([0.0, 0.05])), draw(st.booleans()), hyst,
            draw(st.one_of(st.sampled_from([0.0, -0.0, u_max]), st.floats(0.0, 1.0))),
            draw(st.one_of(st.sampled_from([0.0, -0.0, u_max]), st.floats(0.0, 1.0))),
            d_m + draw(st.sampled_from([0.0, 0.05])) - 0.1, band, tracks)


def _terms_bits(fn, args):
    """fn's outcome on copies of args, every float by its bits, with what it put in the
    copy of tracks"""
    import copy

    args = copy.deepcopy(args)
    try:
        out = fn(*args)
    except (ZeroDivisionError, OverflowError, ValueError, TypeError) as e:
        return type(e).__name__
    geo, ups, los, *rest = out
    new_band = rest[-1]
    return ([_bits(tuple(g)) for g in geo], [_bits(tuple(p)) for p in ups],
            [_bits(tuple(p)) for p in los], _bits(tuple(rest[:-1])),
            None if new_band is None else sorted(new_band),
            None if args[-1] is None else sorted((k, _bits(v)) for k, v in args[-1].items()))


@settings(max_examples=2000, deadline=None)
@given(case=_terms_case())
def test_the_pass_over_the_neighbours_is_the_reference_bit_for_bit(case):
    before = list(case[0])
    ref = _terms_bits(dec._speed_terms_py, case)
    assert _terms_bits(dec._fast.speed_terms, case) == ref
    assert case[0] == before


def test_the_pass_over_the_neighbours_keeps_python_s_objects():
    """what Python passes on by reference (an id, a class-B's own position and age, its
    flags) comes back as the same objects, what it makes as floats"""
    b = dec.Neighbour("b01", 1, 0.4, 3.0, 0.0, 1, True, False, False, 0.5, 0.0, False, True)
    a = dec.Neighbour("a07", -0.5, 0.3, 0.2, 0.4, 0.05, False, True, False, 1.0, 0.0, False,
                      False, True)
    args = ([b, a], 0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.8, 1.6, 1.0, 1.0, 0.5, 0.0, False, 0.1,
            0.7, 0.7, 0.75, {"a07"}, {})
    ref_tracks, c_tracks = {}, {}
    ref = dec._speed_terms_py(*args[:-1], ref_tracks)
    out = dec._fast.speed_terms(*args[:-1], c_tracks)
    assert c_tracks == ref_tracks == {"b01": (1, 0.4, -0.0, 0.0, 1)}
    assert [type(v) for v in c_tracks["b01"]] == [int, float, float, float, int]
    assert out[15] is ref[15] == "a07"  # the smallest jammed id (jam_first)
    assert out[21] == ref[21] == 1 and type(out[21]) is int  # the dead robot's x
    assert out[26] == ref[26] == {"a07"}  # the new band
    assert [type(v) for v in out[0][0]] == [type(v) for v in ref[0][0]]


@pytest.mark.parametrize("change", [
    {8: 0.8},  # d_c == d_m: (25)'s blend divides by zero
    {9: 0.8},  # d_eps == d_m: (24)'s blend does
    {5: 1e300},  # a standing silent body's squared distance from a goal overflows
    {"theta": math.inf},  # a neighbour's heading
    {"ids": 5},  # a jammed neighbour's id is not a str: it does not compare with one
], ids=["d_c=d_m", "d_eps=d_m", "overflow", "heading inf", "id int"])
def test_what_python_refuses_in_the_pass_the_compiled_kernel_refuses(change):
    b = dec.Neighbour("b01", 0.5, 0.4, 3.0, 0.0, 0.0, True, False, False, 0.5, 0.0, False,
                      True)
    a = dec.Neighbour("a07", -0.5, 0.3, 0.2, 0.4, 0.05, False, True, False, 1.0, 0.0, False,
                      False, True)
    if "theta" in change:
        a = a._replace(theta=change.pop("theta"))
    if "ids" in change:
        a = a._replace(id=change.pop("ids"))
    args = [[b, a], 0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.8, 1.6, 1.0, 1.0, 0.5, 0.0, False, 0.0,
            0.7, 0.7, 0.75, None, None]
    for k, v in change.items():
        args[k] = v
    with pytest.raises(Exception) as e_ref:  # (whatever it is: the same type is the point)
        dec._speed_terms_py(*args)
    with pytest.raises(type(e_ref.value)):
        dec._fast.speed_terms(*args)


def test_bad_arguments_are_errors_not_crashes():
    with pytest.raises(TypeError):
        dec._fast.guard(0.0, 0.0, 0.0, [], 0.3)
    with pytest.raises(TypeError):
        dec._fast.guard(0.0, 0.0, 0.0, [(1.0,) * 9], 0.3, 0.05, 0.3, "fast", 10.0)
    with pytest.raises(ValueError, match="tuples of 9 fields"):
        dec._fast.escape_plan([(1.0, 2.0)], 0.0, 1.0, 10.0, 0.3, 1.0, None, 0.0, 0.0)
    with pytest.raises(TypeError):
        dec._fast.escape_plan(5, 0.0, 1.0, 10.0, 0.3, 1.0, None, 0.0, 0.0)
    with pytest.raises(TypeError):  # the way to the goal is two floats
        dec._fast.escape_plan([], 0.0, 1.0, 10.0, 0.3, 1.0, None, "north", 0.0)
    with pytest.raises(TypeError):
        dec._fast.max_min([(1.0, "w")], [], -1.0, 1.0)
    with pytest.raises(ZeroDivisionError):
        dec._fast.max_min([(1.0, 0.0)], [(0.5, 0.0)], -1.0, 1.0)
    with pytest.raises(TypeError, match="prev must be a dict"):
        dec._fast.unreversed([], [], None)
    with pytest.raises(ValueError, match="tuples of 9"):
        dec._fast.unreversed([("a",)], [(1.0, 2.0)], {})
    with pytest.raises(IndexError):
        dec._fast.unreversed([], [(0.0,) * 7 + (False, 0.0)], {})
    with pytest.raises(ValueError, match="geo items"):
        dec._fast.unreversed([("a",)], [(0.0,) * 7 + (False, 0.0)], {"a": (1.0, 2.0)})
    with pytest.raises(TypeError):
        dec._fast.repulsion([], 0.0)
    terms = (0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.8, 1.6, 1.0, 1.0, 0.5, 0.0, False, 0.0, 0.7, 0.7,
             0.75, None, None)
    with pytest.raises(TypeError, match="Neighbours, got list"):
        dec._fast.speed_terms([["a"] * 15], *terms)
    with pytest.raises(ValueError, match="tuples of 15 fields"):
        dec._fast.speed_terms([("a", 0.0)], *terms)
    with pytest.raises(TypeError, match="expected a float, got str"):
        dec._fast.speed_terms([("a", "x") + (0.0,) * 13], *terms)
    with pytest.raises(TypeError):
        dec._fast.speed_terms(5, *terms)
    with pytest.raises(TypeError, match="takes 20 arguments"):
        dec._fast.speed_terms([], *terms[:-1])


class _Clearer:
    """A number whose __float__ empties a list: C that called it mid-read would walk
    freed memory. The compiled functions take exact floats, ints and bools only."""

    def __init__(self, lst):
        self.lst = lst

    def __float__(self):
        self.lst.clear()
        return 0.5

    def __bool__(self):
        self.lst.clear()
        return False


def test_values_that_run_code_are_refused_not_read():
    f = dec._fast
    geo = []
    geo += [(_Clearer(geo), 0.2, 0.5, 0.5, 0.1, 0.0, False, False, 0.5)]
    geo += [(0.3, 0.2, 0.5, 0.5, 0.1, 0.0, False, False, 0.5)] * 40
    with pytest.raises(TypeError, match="expected a float, got _Clearer"):
        f.repulsion(geo, 0.1, 0.0, 1.0, 1.2, 1.0, -2.0, 1.0, 0.5, 2.0, 0.0)
    with pytest.raises(ValueError, match="tuples of 9 fields"):
        f.guard(0.0, 0.5, 0.1, [[0.5] * 9], 0.8, 0.05, 0.35, 1.0, 10.0)
    ups = []
    ups += [(_Clearer(ups), 1.0)] + [(0.3, 1.0)] * 40
    with pytest.raises(TypeError, match="expected a float"):
        f.max_min(ups, [(0.1, 1.0)], -1.0, 1.0)
    geo = []
    geo += [(0.1, 0.2, 0.3, 0.3, 0.5, 0.0, False, _Clearer(geo), 0.5)]
    geo += [(0.1, 0.2, 0.3, 0.3, 0.5, 0.0, False, False, 0.5)] * 40
    with pytest.raises(TypeError, match="expected a bool"):
        f.unreversed([(f"a{k}",) for k in range(41)], geo, {})
    with pytest.raises(TypeError, match="expected a float"):
        f.guard(0.0, _Clearer([]), 0.1, [], 0.8, 0.05, 0.35, 1.0, 10.0)
    nbs = []
    nbs += [dec.Neighbour("a1", 0.3, 0.2, 0.0, _Clearer(nbs), 0.0, False, False, False, 1.0)]
    nbs += [dec.Neighbour("a2", 0.3, 0.2, 0.0, 0.1, 0.0, False, False, False, 1.0)] * 40
    with pytest.raises(TypeError, match="expected a float, got _Clearer"):
        f.speed_terms(nbs, 0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.8, 1.6, 1.0, 1.0, 0.5, 0.0, False,
                      0.0, 0.7, 0.7, 0.75, None, None)
    assert geo and ups and nbs  # nothing was cleared: nothing was called


@pytest.mark.parametrize("case", [
    # (the reference, its compiled twin, the arguments): both raise the same type
    (dec._guard, dec._guard_c, (math.inf, 0.5, 0.1, [], P, 0.0, 0.05, 0.35)),
    (dec._guard, dec._guard_c, (0.0, 0.5, math.inf, [], P, 0.0, 0.05, 0.35)),
    (dec._escape_plan, dec._fast.escape_plan, ([], math.inf, 1.0, 10.0, 0.8, 5.0, None, 0.0,
                                               0.0)),
    (dec._escape_plan, dec._fast.escape_plan, ([], 0.0, 1.0, 10.0, 0.8, 5.0, (math.nan, 1.0),
                                               1.0, 0.0)),
    (dec._escape_plan, dec._fast.escape_plan, ([], 0.0, 1.0, 10.0, 0.8, 5.0, (math.inf, 1.0),
                                               1.0, 0.0)),
    (dec._repulsion_py, dec._fast.repulsion, ([], 0.0, 0.0, 1.0, 1.2, 1.0, -2.0, 1.0, 0.5,
                                              2.0, math.inf)),
    (dec._escape_plan, dec._fast.escape_plan, ([(0.5,) * 8], 0.0, 1.0, 10.0, 0.8, 5.0,
                                               None, 0.0, 0.0)),
    (dec._repulsion_py, dec._fast.repulsion, ([(0.5,) * 8 + (False, 1.0)], 0.0, 0.0, 1.0,
                                              1.2, 1.0, -2.0, 1.0, 0.5, 2.0, 0.0)),
], ids=["theta inf", "omega inf", "escape theta inf", "seed nan", "seed inf", "swirl inf",
        "8 fields", "10 fields"])
def test_what_python_refuses_the_compiled_kernel_refuses(case):
    ref, fast, args = case
    with pytest.raises(Exception) as e_ref:  # (whatever it is: the same type is the point)
        ref(*args)
    with pytest.raises(type(e_ref.value)):
        fast(*args)


def test_a_goal_direction_of_nan_is_read_alike():
    # (decide passes a unit vector or zeros; a NaN compares false either way)
    geo = [(0.9, 0.1, math.hypot(0.9, 0.1), 0.9, -0.5, 0.0, True, True, 0.5),
           (-0.9, 0.2, math.hypot(0.9, 0.2), 0.9, 0.4, 0.0, True, True, 0.5)]
    for g in ((math.nan, 0.0), (0.0, math.nan), (math.inf, -math.inf)):
        assert dec._fast.escape_plan(geo, 0.5, 1.0, 10.0, 0.8, 5.0, None, *g) == \
            dec._escape_plan(geo, 0.5, 1.0, 10.0, 0.8, 5.0, None, *g)


def test_a_seed_may_be_a_list_and_ints_come_back_as_floats():
    geo = [(0.9, 0.1, math.hypot(0.9, 0.1), 0.9, -0.5, 0.0, True, True, 0.5)]
    seed = [dec._GRID36[4][0], 1.0]
    assert dec._fast.escape_plan(geo, 0.0, 1.0, 10.0, 0.8, 5.0, seed, 0.0, 1.0) == \
        dec._escape_plan(geo, 0.0, 1.0, 10.0, 0.8, 5.0, tuple(seed), 0.0, 1.0)
    p = Params(u_max=1, omega_max=4)  # stored as floats: both kernels return floats
    assert type(p.u_max) is float and type(p.omega_max) is float
    geo = [(1.0, 0.0, 1.0, 0.95, 1.0, 0.0, True, True, 0.5)]  # a class-B coming at us
    ref = dec._guard(math.pi, 1.0, 0.0, geo, p, 0.0, 0.05, 0.35)
    assert ref is not None and _bits(dec._guard_c(math.pi, 1.0, 0.0, geo, p, 0.0, 0.05, 0.35)) \
        == _bits(ref) and all(type(x) is float for x in ref)


def test_every_call_of_an_impaired_crowd_run_is_the_same_on_either_kernel(monkeypatch):
    """Each kernel call of a crowd with class-B on a lossy, late channel (hysteresis,
    margin, tracked class-B out of view: what the two bundled runs above do not
    reach), made on both kernels from copies of its arguments: a divergence shows even
    where it would not change the trajectory."""
    import copy
    import tomllib

    from bench.scan import CHANNELS, FAMILIES, to_toml
    from protocol.scenario import parse_scenario
    from world.sim import simulate

    drawn = list(FAMILIES["crowd-kill"](205))
    drawn[1] = 30.0
    sc = parse_scenario(tomllib.loads(to_toml("crowd-kill-205", 205, tuple(drawn),
                                                CHANNELS["bad"])))
    names = ("_guard_search", "_escape_search", "_plan_clearance", "_max_min_search",
             "_repulsion", "_unreversed_search", "_speed_terms")
    calls = dict.fromkeys(names, 0)
    diffs = []

    def shadow(name, py, c):
        def both(*args):
            calls[name] += 1
            a_py, a_c = copy.deepcopy(args), copy.deepcopy(args)
            r_py, r_c = _outcome(py, *a_py), _outcome(c, *a_c)
            if name == "_unreversed_search":
                r_py, r_c = (r_py, _bits(tuple(a_py[2].vel.items()))), (
                    r_c, _bits(tuple(a_c[2].vel.items())))
            if name == "_speed_terms":
                r_py, r_c = _terms_bits(py, args), _terms_bits(c, args)
            if r_py != r_c and len(diffs) < 5:
                diffs.append((name, args))
            return py(*args)
        return both

    for name, py, c in zip(names, dec._KERNEL["python"], dec._KERNEL["c"], strict=True):
        monkeypatch.setattr(dec, name, shadow(name, py, c))
    simulate(sc)
    assert not diffs, diffs[0]
    assert all(calls.values()), calls  # every kernel was exercised


def _run(name, kernel):
    from protocol.scenario import load_scenario
    from world.sim import simulate

    dec.set_kernel(kernel)
    try:
        res = simulate(load_scenario(name, ["sim.duration=40"]))
    finally:
        dec.set_kernel("c")
    summary = dict(res.summary)
    del summary["runtime"]  # wall time
    return res.world.poses, summary


@pytest.mark.parametrize("name", ["paper-20-classB", "circle"])
def test_a_simulation_is_identical_on_either_kernel(name):
    poses_c, summary_c = _run(name, "c")
    poses_py, summary_py = _run(name, "python")
    assert np.array_equal(poses_c, poses_py)
    assert summary_c == summary_py
    if name == "paper-20-classB":  # both searches ran
        assert summary_c["rules"]["guard"] > 0
        assert summary_c["rules"]["escape"] > 0


def test_no_call_leaks_what_it_makes():
    """Reference counts done right: thousands of calls, on success and error paths,
    leave the traced memory where it was (a leaked tuple or float per call would be
    hundreds of kB here)."""
    import tracemalloc

    geo = [(0.5, 0.2, 0.54, 0.5, -0.3, 0.1, False, False, 0.5),
           (-0.6, 0.4, 0.72, 0.7, 0.2, 0.0, True, True, 0.2)]
    nbs = [("a1",), ("b1",)]
    rev = {"a1": (0.5, 0.2, 0.54, 0.5, 0.3, -0.1, False, False, 0.5)}
    f = dec._fast
    terms_nbs = [
        dec.Neighbour("b01", 0.5, 0.4, 3.0, 0.0, 0.0, True, False, False, 0.5, 0.0, False,
                      True),
        dec.Neighbour("a07", -0.5, 0.3, 0.2, 0.4, 0.05, False, True, False, 1.0, 0.02, False,
                      False, True)]
    # (called bare, not under pytest.raises, which keeps what it caught)
    bad = ((f.unreversed, (nbs, [(1.0,)], rev)),
           (f.max_min, ([(1.0, 0.0)], [(0.5, 0.0)], -1.0, 1.0)),
           (f.escape_plan, ([(1.0, 2.0)], 0.0, 1.0, 10.0, 0.3, 1.0, None, 0.0, 0.0)),
           (f.speed_terms, (terms_nbs, 0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.8, 0.8, 1.0, 1.0, 0.5,
                            0.0, False, 0.0, 0.7, 0.7, 0.75, None, {})))

    def calls():
        f.guard(0.0, 0.5, 0.1, geo, 0.8, 0.05, 0.35, P.u_max, P.omega_max)
        f.escape_plan(geo, 0.0, 1.0, 10.0, 0.8, 5.0, (dec._GRID36[3][0], 1.0), 0.0, 1.0)
        f.plan_clearance(geo, 0.1, 1.0, 0.0, 1.0, 0.8, 5.0)
        f.max_min([(0.2, 1.0), (0.5, 2.0)], [(0.3, 1.0), (-0.1, 0.5)], -1.0, 1.0)
        f.repulsion(geo, 0.1, 0.0, 0.3, 1.25, 1.0, -2.0, 1.0, 0.5, 2.0, 0.3)
        f.unreversed(nbs, geo, rev)
        f.speed_terms(terms_nbs, 0.0, 0.0, 1.0, 0.0, 1.0, 0.5, 0.8, 1.6, 1.0, 1.0, 0.5, 0.05,
                      True, 0.1, 0.7, 0.7, 0.75, {"a07"}, {})
        for fn, args in bad:
            try:
                fn(*args)
            except (ValueError, ZeroDivisionError):
                pass
            else:
                raise AssertionError(f"{fn.__name__}{args}: no error")

    calls()
    tracemalloc.start()
    try:
        for _ in range(200):
            calls()
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(5000):
            calls()
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 4_000, f"{grown} bytes more after 5000 rounds"
