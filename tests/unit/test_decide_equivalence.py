"""_max_min's shortcut returns bit for bit what trying every candidate returns.

The simulations are chaotic: a last-bit change in the squeeze compromise once
changed outcomes in multi-host tests. So the bisection in _max_min_split is
checked against the exhaustive search it replaced (kept verbatim below), on
plain random bounds and on bounds built to tie: repeated values, ±0, values at
the ends of the interval, tiny and zero weights.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import protocol.decision as dec


def _exhaustive(bounds, low, high):
    """The original _max_min: every upper × lower crossing, every bound at each."""
    cands = [low, high]
    for up_a, va, _la, wa in bounds:
        if not up_a:
            continue
        for up_b, vb, _lb, wb in bounds:
            if not up_b:
                u = (wa * va + wb * vb) / (wa + wb)
                if low < u < high:
                    cands.append(u)
    best_u = low
    best = -math.inf
    for u in cands:
        worst = math.inf
        for up, v, _lev, w in bounds:
            sl = w * ((v - u) if up else (u - v))
            if sl < worst:
                worst = sl
        if worst > best:
            best = worst
            best_u = u
    return best_u


def _bits(f):
    return struct.pack("<d", f)


def _outcome(fn, bounds, low, high):
    try:
        return _bits(fn(bounds, low, high))
    except ZeroDivisionError:
        return "ZeroDivisionError"


_values = st.one_of(st.floats(-1.0, 1.0),
                    st.sampled_from([1.0, -1.0, 0.0, -0.0, 0.5, -0.5, 0.25, 0.1, 0.2, 0.3,
                                     1 / 3, -1 / 3]))
_weights = st.one_of(st.floats(0.05, 20.0),
                     st.sampled_from([1.0, 2.0, 3.0, 0.5, 0.05, 20.0, 1e-9, 0.0]))
_bounds = st.lists(st.tuples(st.booleans(), _values, st.integers(0, 2), _weights),
                   min_size=1, max_size=16)


@pytest.mark.parametrize("few", [dec._FEW, -1])
@settings(max_examples=1500, deadline=None)
@given(bounds=_bounds, ends=st.sampled_from([(-1.0, 1.0), (-0.5, 0.75), (-1.0, -1.0)]))
def test_max_min_is_bit_identical_to_the_exhaustive_search(few, bounds, ends):
    low, high = ends
    saved = dec._FEW
    dec._FEW = few  # -1: the bisection even for a single pair
    try:
        got = _outcome(dec._max_min, bounds, low, high)
    finally:
        dec._FEW = saved
    assert got == _outcome(_exhaustive, bounds, low, high)


def test_max_min_ties_go_to_the_first_candidate(monkeypatch):
    monkeypatch.setattr(dec, "_FEW", -1)
    # Every crossing is 0.0 or -0.0 and they all tie: the first one wins.
    bounds = [(True, -0.0, 2, 1.0), (False, -0.0, 2, 1.0), (True, 0.0, 2, 1.0),
              (False, 0.0, 2, 1.0), (True, -0.0, 2, 2.0), (False, 0.0, 2, 2.0)]
    assert _bits(dec._max_min(bounds, -1.0, 1.0)) == _bits(_exhaustive(bounds, -1.0, 1.0))
