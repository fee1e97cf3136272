"""The numpy baseline that `make bench` times `zfleet sim` against computes the same
controls as decide(): otherwise the speed ratio compares two different protocols.

(Found by this test's absence: the baseline had drifted, leaving out the pincer
escape, the saturation of (25) and the plane choice, and the benchmark's own situations gave decide
no inflation while giving the baseline u_max × age, so the two differed by 0.5 m/s
and 20 rad/s while docs/benchmarks.md said "same math".) The guard is in both.
"""

from __future__ import annotations

from bench.sim import agreement


def test_the_baseline_and_decide_give_the_same_controls():
    # 0-8 neighbours in their bands, class-B among them from 4 up (pincers and the
    # escape included), five calls each with memory carried over; every other
    # situation with stale information, for the plane choice; every third run again
    # (47 of them) with the class-A neighbours reversing at every call, for the guard's
    # reversal rule; every fourth (35) again parked on its goal, for stepping aside for a
    # neighbour busy with a class-B (a broken mirror of it gave du = 0.5 m/s here)
    # every fifth (28) again turning at 2 rad/s, for turning at the limit (with the
    # default parameters it never acts); every sixth (24) three times more with a dead
    # robot beside a goal 0.9 m off: covering it, just past it (jammed by either clock),
    # homed past already from beyond d_c, and a goal 0.3 m off on its ring (removing any
    # of the baseline's mirrors of those rules gave du 0.34 m/s or dω 0.5-7 rad/s; the
    # ring's closing in or scaled tangent, dω 0.4 rad/s or more)
    ag = agreement(n_sets=140)
    assert ag["calls"] == 700 + 47 * 5 + 35 * 5 + 28 * 5 + 24 * (5 + 5 + 3 + 3 + 3)
    assert ag["blocked"] >= 30 and ag["home_dead"] >= 15
    assert ag["plane"] > 50 and ag["guard"] > 100
    assert ag["escape"] > 15  # the escape's plan (Robust.escape_horizon) included
    assert ag["reversals"] > 10
    assert ag["step_aside"] >= 5
    assert ag["turn_first"] >= 20
    assert ag["du"] < 1e-9
    assert ag["domega"] < 1e-9


def test_the_baseline_mirrors_the_swirl_gate_on_b_silent():
    # Jammed behind a class-A neighbour (held at the same pose past jam_time), which
    # says b: the swirl is off if its b comes from a true class-B, on if from silent
    # class-A alone (b_silent). The agreement's five calls per situation never jam.
    import math

    import numpy as np

    from bench.numpy_baseline import MemNp, NbInfo, bump_coefficients, decide_np, make_goal
    from protocol.decision import Goal, Memory, Neighbour, decide
    from protocol.fields import AgentBump
    from protocol.params import Params, Robust

    p, rb = Params(swirl=0.5, jam_time=1.0), Robust()
    bump = AgentBump(p.d_r, p.d_c)
    coef = bump_coefficients(p.d_r, p.d_c)
    dcoef = np.polyder(coef)
    omegas = {}
    for b_silent in (False, True):
        nb = Neighbour("k", 0.95, 0.05, math.pi, 0.0, 0.0, False, True, False, p.u_max, 0.0,
                       b_silent=b_silent)
        nbi = NbInfo("k", np.array([0.95, 0.05]), math.pi, 0.0, 0.0, False, True, False,
                     p.u_max, name="k", b_silent=b_silent)
        m1, m2 = Memory(0.05), MemNp(period=0.05)
        for _ in range(40):  # 2 s, twice jam_time
            d = decide(0.0, 0.0, 0.0, Goal.make(20.0, 0.0, 0.0), [nb], p, rb, m1, (), bump)
            u, w, *_ = decide_np(np.zeros(2), 0.0, make_goal(20.0, 0.0, 0.0), [nbi], p, rb,
                                 m2, coef, dcoef)
            assert abs(d.u - u) < 1e-9 and abs(d.omega - w) < 1e-9
        assert m1.jam >= p.jam_time and m2.jam >= p.jam_time
        omegas[b_silent] = d.omega
    assert omegas[True] != omegas[False]  # the swirl turned one and not the other


def test_the_baseline_mirrors_the_busy_gate_on_b_silent():
    # Parked on its goal, a class-A neighbour 1 m east backing into it at 0.4 m/s and
    # saying b: made way for if its b comes from a true class-B, not if from silent
    # class-A alone (b_silent).
    import math

    import numpy as np

    from bench.numpy_baseline import MemNp, NbInfo, bump_coefficients, decide_np, make_goal
    from protocol.decision import Goal, Memory, Neighbour, decide
    from protocol.fields import AgentBump
    from protocol.params import Params, Robust

    p, rb = Params(), Robust()
    bump = AgentBump(p.d_r, p.d_c)
    coef = bump_coefficients(p.d_r, p.d_c)
    dcoef = np.polyder(coef)
    speeds = {}
    for b_silent in (False, True):
        nb = Neighbour("k", 1.0, 0.0, 0.0, -0.4, 0.0, False, True, False, p.u_max, 0.0,
                       b_silent=b_silent)
        nbi = NbInfo("k", np.array([1.0, 0.0]), 0.0, -0.4, 0.0, False, True, False,
                     p.u_max, name="k", b_silent=b_silent)
        m1, m2 = Memory(0.05), MemNp(period=0.05)
        d = decide(0.0, 0.0, math.pi, Goal.make(0.0, 0.0, math.pi), [nb], p, rb, m1, (), bump)
        u, w, *_ = decide_np(np.zeros(2), math.pi, make_goal(0.0, 0.0, math.pi), [nbi], p, rb,
                             m2, coef, dcoef)
        assert abs(d.u - u) < 1e-9 and abs(d.omega - w) < 1e-9
        speeds[b_silent] = (m1.n_yield, d.u)
    assert speeds[False] == (1, p.yield_speed)  # west, away from k, at yield_speed
    assert speeds[True][0] == 0 and speeds[True][1] < p.yield_speed


def test_the_baseline_mirrors_homing_from_d_r_after_a_push():
    # Arrived, then 0.6 m off between two neighbours parked 0.9 m from the goal: homing
    # from d_r (the goal term alone, straight at the goal) in both, and the field (19),
    # pointing away, for an agent never home yet, in both.
    import math

    import numpy as np

    from bench.numpy_baseline import MemNp, NbInfo, bump_coefficients, decide_np, make_goal
    from protocol.decision import Goal, Memory, Neighbour, decide
    from protocol.fields import AgentBump
    from protocol.params import Params, Robust

    p, rb = Params(), Robust()
    bump = AgentBump(p.d_r, p.d_c)
    coef = bump_coefficients(p.d_r, p.d_c)
    dcoef = np.polyder(coef)
    nbs = [Neighbour(k, 0.0, y, math.pi, 0.0, 0.0, False, False, False, p.u_max, 0.0)
           for k, y in (("k1", 0.9), ("k2", -0.9))]
    nbis = [NbInfo(k, np.array([0.0, y]), math.pi, 0.0, 0.0, False, False, False, p.u_max,
                   name=k) for k, y in (("k1", 0.9), ("k2", -0.9))]
    omegas = {}
    for was_home in (True, False):
        m1, m2 = Memory(0.05), MemNp(period=0.05)
        m1.arrived = m2.arrived = was_home
        for _ in range(3):
            d = decide(-0.6, 0.0, 0.3, Goal.make(0.0, 0.0, 0.0), nbs, p, rb, m1, (), bump)
            u, w, *_ = decide_np(np.array([-0.6, 0.0]), 0.3, make_goal(0.0, 0.0, 0.0), nbis,
                                 p, rb, m2, coef, dcoef)
            assert abs(d.u - u) < 1e-9 and abs(d.omega - w) < 1e-9
        assert m1.returning == m2.returning == was_home
        omegas[was_home] = d.omega
    assert omegas[True] < 0.0 < omegas[False]  # turning to the goal (φ = 0), or away (π)


def _side_by_side():
    """decide() and decide_np() stepped together, the agent parked at first: each step
    is from (x, 0, θ), to a goal at the origin, with class-A neighbours given as
    (x, y, θ, u, jam) and class-B ones as (x, y, θ, u) (silent class-A with
    ``silent``), and must give the same control in both. Returns the step function
    and the two memories."""
    import numpy as np

    from bench.numpy_baseline import MemNp, NbInfo, bump_coefficients, decide_np, make_goal
    from protocol.decision import Goal, Memory, Neighbour, decide
    from protocol.fields import AgentBump
    from protocol.params import Params, Robust

    p, rb = Params(), Robust()
    bump = AgentBump(p.d_r, p.d_c)
    coef = bump_coefficients(p.d_r, p.d_c)
    dcoef = np.polyder(coef)
    m1, m2 = Memory(0.05, "p"), MemNp(period=0.05, owner="p")
    m1.arrived = m2.arrived = True

    def step(x, theta, goal_theta, nbs, class_b=(), silent=False):
        a = [Neighbour("k", kx, ky, th, u, 0.0, False, False, False, p.u_max, 0.0, jam=jam)
             for kx, ky, th, u, jam in nbs]
        b = [NbInfo("k", np.array([kx, ky]), th, u, 0.0, False, False, False, p.u_max,
                    name="k", jam=jam) for kx, ky, th, u, jam in nbs]
        a += [Neighbour("o", kx, ky, th, u, 0.0, True, False, False, 0.3, silent=silent)
              for kx, ky, th, u in class_b]
        b += [NbInfo("o", np.array([kx, ky]), th, u, 0.0, True, False, False, 0.3, name="o",
                     silent=silent) for kx, ky, th, u in class_b]
        d = decide(x, 0.0, theta, Goal.make(0.0, 0.0, goal_theta), a, p, rb, m1, (), bump)
        u, w, *_ = decide_np(np.array([x, 0.0]), theta, make_goal(0.0, 0.0, goal_theta), b,
                             p, rb, m2, coef, dcoef)
        assert abs(d.u - u) < 1e-9 and abs(d.omega - w) < 1e-9
        return d

    return step, m1, m2


def test_the_baseline_mirrors_stepping_off_a_jammed_neighbour_s_line():
    # Parked on its goal, a jammed class-A neighbour 1 m east heading west at it: 100
    # calls (5 s) straight away from it, then off its line of travel, in both.
    import math

    step, m1, m2 = _side_by_side()
    omegas = [step(0.0, math.pi, math.pi, [(1.0, 0.1, math.pi, 0.0, True)]).omega
              for _ in range(101)]
    assert m1.aside >= 5.0 and m2.aside >= 5.0
    # facing west, away from k: first hardly turning, then turning south, off k's line
    assert abs(omegas[0]) < abs(omegas[-1]) and omegas[-1] > 0.0


def test_the_baseline_mirrors_giving_up_a_pinned_stepping_aside_and_the_returning_u_eps():
    # (1) Parked, a jammed neighbour 1 m east, held where it is: 10 s of stepping aside
    # that does not move it, then 10 s without; (2) pushed 5 cm off its goal into a
    # conflict, then 0.8 m off: u_iε not below u_c. Both the same in the baseline.
    import math

    step, m1, m2 = _side_by_side()
    for _ in range(420):
        step(0.0, math.pi, math.pi, [(1.0, 0.1, math.pi, 0.0, True)])
        assert (m1.aside_rest > 0.0) == (m2.aside_rest > 0.0)
    assert 200 <= m1.n_yield <= 240  # 10 s stepping aside, 10 s resting, then again

    step, m1, m2 = _side_by_side()
    step(0.05, math.pi, 0.0, [(1.15, 0.0, 0.0, 0.0, False)])
    d = step(0.8, math.pi, 0.0, [(1.9, 0.0, 0.0, 0.0, False)])
    assert m1.returning and m2.returning
    assert abs(d.u - 0.5 * math.tanh(0.8)) < 1e-12
    # ... but not with a class-B in view
    step, m1, m2 = _side_by_side()
    step(0.05, math.pi, 0.0, [(1.15, 0.0, 0.0, 0.0, False)])
    d = step(0.8, math.pi, 0.0, [(1.9, 0.0, 0.0, 0.0, False)], [(0.8, -1.22, 0.0, 0.0)])
    assert abs(d.u - 0.5 * math.tanh(0.05)) < 1e-12
    # ... where a silent class-A is no class-B
    step, m1, m2 = _side_by_side()
    step(0.05, math.pi, 0.0, [(1.15, 0.0, 0.0, 0.0, False)])
    d = step(0.8, math.pi, 0.0, [(1.9, 0.0, 0.0, 0.0, False)], [(0.8, -1.22, 0.0, 0.0)],
             silent=True)
    assert abs(d.u - 0.5 * math.tanh(0.8)) < 1e-12
