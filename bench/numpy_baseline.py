"""BASELINE ONLY — not used by the product.

A plain numpy re-implementation of ``zfleet sim`` for one kind of scenario,
written the way a typical numpy user would write it: a per-agent Python loop,
positions and headings as ``np.array`` 2-vectors, ``np.linalg.norm``,
``np.dot``, ``np.arctan2`` per neighbour, and numpy all-pairs distances of the
whole fleet at every integration step. ``python -m bench`` times it against
``world.sim.simulate`` on the same scenario (the acceptance check asks ours to
be at least twice as fast), and checks that the two give similar results.

It does the same math as ``protocol.decision.decide`` + ``field_and_rate``
(``tests/unit/test_baseline.py`` holds the two to the same controls): the speed
law (23)–(25) applied as bounds (max-min compromise when squeezed, held u_iε,
hysteresis band, arrival latch and re-approach), the field (19)–(21) with the
dipole (8) and class-B and busy nodes weighted by k_b, homing near a clear goal,
the swirl of jammed class-A nodes, parked agents stepping aside for jammed ones,
the pincer escape, the plane choice, φ̇ analytic and faded, steering (26) with
saturation; and the same knowledge model as the simulator with a perfect
channel: poses sensed within R_c with their speeds, flags from the message each
class-A neighbour sent the period before (age one control period, distances
inflated by u_max × age), the stale-information rules of ``build_neighbours``
(silent bodies as class-B at their sensed speed + silent_margin, trust_age, a
class-A with a class-B in its range assumed busy). Kinematics are the exact
unicycle arcs of ``world.kinematics``, vectorised, controls held for a control
period (Jacobi: everybody decides from the same snapshot).

Not covered (it raises instead): static obstacles, faults, and a channel with
delay, jitter, loss or a range other than R_c.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from protocol.decision import _TURN_RADIUS  # the same floor of wide turns as decide
from protocol.scenario import Scenario

TINY = 1e-12


@dataclass
class NbInfo:
    """A neighbour as the decision sees it."""

    id: int
    r: np.ndarray  # position (2,)
    theta: float
    u: float
    age: float
    is_b: bool
    b: bool
    nc: bool
    ubound: float
    busy: bool = False  # its own message said nc (build_neighbours' Neighbour.busy)
    jam: bool = False  # its own message said it is jammed
    name: str = ""  # its agent id (who steps aside for whom)
    silent: bool = False  # a class-A treated as class-B because it fell silent
    b_silent: bool = False  # its message said its b comes from silent class-A alone


@dataclass
class GoalNp:
    r: np.ndarray  # position (2,)
    p: np.ndarray  # unit vector of the goal heading (2,)


@dataclass
class MemNp:
    u_eps: float | None = None
    in_conflict: bool = False
    arrived: bool = False
    returning: bool = False  # pushed off the goal after arriving: homes from d_r (as decide)
    aim: GoalNp | None = None
    band: set = field(default_factory=set)
    heard: dict = field(default_factory=dict)  # sender -> (t, u, b, nc, jam, b_silent)
    seen: dict = field(default_factory=dict)  # sensed but not heard: since when
    period: float = 0.05  # s, control period
    best: float = np.inf  # m, nearest to the goal in this conflict
    jam: float = 0.0  # s, in this conflict without progress
    jammed: bool = False  # jam reached jam_time in this conflict (broadcast)
    stall: float = 0.0  # s without progress, kept for 2 s out of d_c (the id rule)
    stall_best: float = np.inf  # m, nearest to the goal since the stall began
    stall_out: float = 0.0  # s since the last neighbour left d_c
    home_dead: bool = False  # homing past a dead robot beside the goal (as decide)
    yield_t: float = 0.0  # s, left of stepping aside
    aside: float = 0.0  # s, stepping aside without a break (as decide)
    aside_pin: tuple | None = None  # (where, aside then): has stepping aside moved it?
    aside_rest: float = 0.0  # s left without stepping aside for jammed neighbours
    escape: bool = False  # escaping a pincer of class-B
    plan: tuple | None = None  # ... the last period's plan (direction, speed), if it planned
    stale: bool = False  # stale information seen while class-B are near (plane choice)
    owner: str = ""  # own agent id
    vel: dict = field(default_factory=dict)  # class-A neighbour -> velocity, last period
    # class-B sensed in the last escape_horizon s -> (position, velocity, s since) (as decide)
    tracks: dict = field(default_factory=dict)


def make_goal(x: float, y: float, theta: float) -> GoalNp:
    return GoalNp(np.array([x, y]), np.array([np.cos(theta), np.sin(theta)]))


def wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def bump_coefficients(d_r: float, d_c: float) -> np.ndarray:
    """(21) as a cubic in d (highest power first), 1 at d_r and 0 at d_c."""
    D = (d_r - d_c) ** 3
    return np.array([-2.0 / D, 3.0 * (d_r + d_c) / D, -6.0 * d_r * d_c / D,
                     d_c * d_c * (3.0 * d_r - d_c) / D])


ASIDE_OFF = 5.0  # s (as decide's _ASIDE_OFF)
PIN_TIME, PIN_MOVE, PIN_REST = 10.0, 0.1, 10.0  # s, m, s (as decide's _PIN_*)


def out_of_the_way_np(geo, nbrs, d_c):
    """Stepping aside for long: off a jammed neighbour's line of travel (as decide)."""
    out = list(geo)
    for k, (nb, (r_ki, d, de)) in enumerate(zip(nbrs, geo, strict=True)):
        if nb.is_b or not nb.jam or de > d_c:
            continue
        eta_k = np.array([np.cos(nb.theta), np.sin(nb.theta)])
        along = np.dot(r_ki, eta_k)
        if along <= 0.0:
            continue
        perp = r_ki - along * eta_k
        n = np.linalg.norm(perp)
        if n < 1e-3 * d:
            perp, n = np.array([-eta_k[1], eta_k[0]]), 1.0
        out[k] = (perp * d / n, d, de)
    return out


def field_np(r, v, goal, nbrs, geo, p, coef, dcoef, swirl=0.0, attract=True):
    """F*_i of (19) at r, its direction φ and φ̇ along ṙ = v (without the goal
    term if not ``attract``)."""
    delta = r - goal.r
    pg = goal.p
    pr = np.dot(pg, delta)
    rr = np.dot(delta, delta)
    F = 2.0 * pr * delta - pg * rr
    n = np.linalg.norm(F)
    if n > TINY:
        Fd = 2.0 * (np.dot(pg, v) * delta + pr * v) - 2.0 * pg * np.dot(delta, v)
        G = F / n
        Gd = (Fd - G * np.dot(G, Fd)) / n
    else:
        G = np.zeros(2)
        Gd = np.zeros(2)
    if not attract:
        G = np.zeros(2)
        Gd = np.zeros(2)
        n = 0.0
    if not nbrs:
        if n <= TINY:
            return np.zeros(2), 0.0, 0.0
        return G, np.arctan2(G[1], G[0]), G[0] * Gd[1] - G[1] * Gd[0]
    prod = 1.0
    prod_dot_sum = 0.0
    saturated = False
    rep = np.zeros(2)
    rep_d = np.zeros(2)
    for nb, (r_ki, d, _de) in zip(nbrs, geo, strict=True):
        if d > p.d_c or d < TINY:
            continue
        nvec = r_ki / d
        w = v - nb.u * np.array([np.cos(nb.theta), np.sin(nb.theta)])
        ddot = np.dot(nvec, w)
        if d < p.d_r:
            s = 1.0
            sdot = 0.0
            saturated = True
        else:
            s = np.polyval(coef, d)
            sdot = np.polyval(dcoef, d) * ddot
            prod *= 1.0 - s
            if s < 1.0:
                prod_dot_sum += sdot / (1.0 - s)
        if nb.is_b or nb.busy:
            s *= p.k_b
            sdot *= p.k_b
        ndot = (w - nvec * ddot) / d
        if swirl and not nb.is_b:
            rot = np.array([[np.cos(swirl), -np.sin(swirl)], [np.sin(swirl), np.cos(swirl)]])
            nvec = rot @ nvec
            ndot = rot @ ndot
        rep = rep + s * nvec
        rep_d = rep_d + sdot * nvec + s * ndot
    if saturated:
        prod = 0.0
        pdot = 0.0
    else:
        pdot = -prod * prod_dot_sum
    Fs = prod * G + rep
    n2 = np.dot(Fs, Fs)
    if n2 <= TINY:
        return Fs, 0.0, 0.0
    Fsd = pdot * G + prod * Gd + rep_d
    return Fs, np.arctan2(Fs[1], Fs[0]), (Fs[0] * Fsd[1] - Fs[1] * Fsd[0]) / n2


def max_min(bounds, low, high):
    """argmax over [low, high] of min_k w_k · slack_k(u) (same rule as the product)."""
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
    best = -np.inf
    for u in cands:
        worst = min(w * ((v - u) if up else (u - v)) for up, v, _l, w in bounds)
        if worst > best:
            best = worst
            best_u = u
    return best_u


def turn_first_np(theta, phi, phi_dot, u, floor, k_w, om, rho):
    """(u, ω) once (26) asks for more than ω_max (as decide): u scaled by cos⁺ of the
    heading error, not below ``floor`` nor ω_max · _TURN_RADIUS ϱ, and (26) again with φ̇
    scaled alike."""
    e = wrap(theta - phi)
    un = max(u * max(np.cos(e), 0.0), floor, om * _TURN_RADIUS * rho)
    if un >= u:
        return u, np.clip(-k_w * e + phi_dot, -om, om)
    return un, np.clip(-k_w * e + phi_dot * un / u, -om, om)


def escape_np(nbrs, geo, p):
    """The pincer escape heading (as decide's _escape_heading): the direction of
    travel at u_max that maximises the smallest weighted opening rate over the
    threats, None unless two or more class-B within d_c are closing in."""
    d_eps = p.d_r - p.epsilon
    w, e, c = [], [], []
    n_closing = 0
    for nb, (r_ki, d, de) in zip(nbrs, geo, strict=True):
        if d <= TINY or de > (p.d_c if nb.is_b else d_eps):
            continue
        ev = r_ki / d
        closing = np.dot(ev, nb.u * np.array([np.cos(nb.theta), np.sin(nb.theta)]))
        n_closing += bool(nb.is_b and closing > 0.02)
        w.append(1.0 / (max(de, 0.0) + 0.05))
        e.append(ev)
        c.append(closing)
    if n_closing < 2:
        return None
    w, e, c = np.array(w), np.array(e), np.array(c)

    def score(a):
        return np.min(w * (e @ (p.u_max * np.array([np.cos(a), np.sin(a)])) - c))

    angles = 2.0 * np.pi * np.arange(16) / 16
    scores = [score(a) for a in angles]
    k = int(np.argmax(scores))
    best_a, best = angles[k], scores[k]
    step = 2.0 * np.pi / 32
    for _ in range(3):
        for a in (best_a - step, best_a + step):
            sc = score(a)
            if sc > best:
                best, best_a = sc, a
        step *= 0.5
    return wrap(best_a)


def track_np(mem, nbrs, keep):
    """decide's Memory.tracks: each class-B in view as it is now, the others one period
    older, forgotten after ``keep`` s."""
    here = set()
    for nb in nbrs:
        if nb.is_b:
            mem.tracks[nb.id] = (nb.r.copy(), nb.u * np.array([np.cos(nb.theta),
                                                               np.sin(nb.theta)]), nb.age)
            here.add(nb.id)
    for k in [k for k in mem.tracks if k not in here]:
        pos, vel, age = mem.tracks[k]
        if age + mem.period > keep:
            del mem.tracks[k]
        else:
            mem.tracks[k] = (pos, vel, age + mem.period)


def with_tracks_np(mem, nbrs, geo, r, sense):
    """``nbrs`` and ``geo`` with each tracked class-B out of view where it is now at its
    velocity then; a track that puts it within ``sense`` of us is dropped (as decide)."""
    here = {nb.id for nb in nbrs}
    nbrs, geo = list(nbrs), list(geo)
    for k, (pos, vel, age) in list(mem.tracks.items()):
        if k in here:
            continue
        at = pos + vel * age
        d = np.linalg.norm(r - at)
        if d < sense:
            del mem.tracks[k]
            continue
        nbrs.append(NbInfo(k, at, float(np.arctan2(vel[1], vel[0])), float(np.linalg.norm(vel)),
                           0.0, True, False, False, 0.0))
        geo.append((r - at, d, d))
    return nbrs, geo


def escape_plan_np(nbrs, geo, theta, p, horizon, margin=0.0, g=None):
    """The pincer escape's plan (as decide's _escape_plan): of 36 directions × {1, ½}
    u_max, each a turn in place at ω_max (the nearer way round, forwards or backwards)
    and then straight on, the one with the largest nearest approach minus d_m to every
    neighbour at its velocity (class-B over ``horizon``, class-A over 0.8 s; capped at
    0.3 m), then the faster, then one that does not turn its back on the goal (``g``,
    its unit vector), then the less turning, then the first: (direction, speed)."""
    g = np.zeros(2) if g is None else g
    best_key, best = (-np.inf, 0.0, 0.0, 0.0), (theta, 0.0)
    for k in range(36):
        a = 2.0 * np.pi * k / 36
        fwd = 0.0 if np.cos(a) * g[0] + np.sin(a) * g[1] < 0.0 else 1.0
        for sp in (p.u_max, 0.5 * p.u_max):
            clear, turn = plan_clear_np(nbrs, geo, theta, a, sp, p, horizon, margin)
            key = (clear, sp, fwd, -turn)
            if key > best_key:
                best_key, best = key, (a, sp)
    return best


def plan_clear_np(nbrs, geo, theta, a, sp, p, horizon, margin=0.0):
    """One move of the plan: turn in place to direction ``a`` (the nearer way round)
    and drive straight at ``sp``; (its nearest approach minus d_m, capped at 0.3 m;
    the turn's time, s)."""
    e = abs(wrap(a - theta))
    turn = min(e, np.pi - e) / p.omega_max
    if not nbrs:
        return 0.3, turn
    R = np.array([r for r, _d, _de in geo])  # (N, 2): r_i − r_k
    V = np.array([nb.u * np.array([np.cos(nb.theta), np.sin(nb.theta)]) for nb in nbrs])
    T_end = np.array([horizon if nb.is_b else 0.8 for nb in nbrs])
    ww = np.sum(V * V, axis=1)
    t1 = np.minimum(turn, T_end)
    # standing while it turns: r moves at −v_k
    t = np.where(ww > 1e-12, np.sum(R * V, axis=1) / np.where(ww > 1e-12, ww, 1.0), 0.0)
    t = np.clip(t, 0.0, t1)
    m = np.sum((R - V * t[:, None]) ** 2, axis=1)
    B = R - V * t1[:, None]
    W = sp * np.array([np.cos(a), np.sin(a)]) - V
    w2 = np.sum(W * W, axis=1)
    t = np.where(w2 > 1e-12, -np.sum(B * W, axis=1) / np.where(w2 > 1e-12, w2, 1.0), 0.0)
    t = np.clip(t, 0.0, T_end - t1)
    m2 = np.sum((B + W * t[:, None]) ** 2, axis=1)
    m = np.where(T_end > t1, np.minimum(m, m2), m)
    return min(float(np.sqrt(m.min())) - (p.d_m + margin), 0.3), turn


def nearest_np(vd, planes, u_max):
    """The point of the disc |v| ≤ u_max nearest ``vd`` with n·v ≥ b for every (n, b)
    of ``planes``; None if there is none (incremental, as RVO2's linearProgram2)."""
    v = vd if np.linalg.norm(vd) <= u_max else vd * (u_max / np.linalg.norm(vd))
    for i, (n, b) in enumerate(planes):
        if np.dot(n, v) >= b - 1e-9:
            continue
        if b * b > u_max * u_max:
            return None
        h = np.sqrt(u_max * u_max - b * b)
        tau = np.array([-n[1], n[0]])
        pt = b * n
        tl, tr = -h, h
        for m, bj in planes[:i]:
            den = np.dot(m, tau)
            num = bj - np.dot(m, pt)
            if abs(den) < 1e-12:
                if num > 1e-9:
                    return None
                continue
            if den > 0.0:
                tl = max(tl, num / den)
            else:
                tr = min(tr, num / den)
            if tl > tr:
                return None
        v = pt + np.clip(np.dot(tau, vd), tl, tr) * tau
    return v


def plane_np(vd, nbrs, geo, p, gamma):
    """decide's _plane_velocity: the velocity nearest ``vd`` meeting every neighbour's
    bound as a half-plane, else the class-B ones alone, else None."""
    d_eps = p.d_r - p.epsilon
    pb, pa = [], []
    for nb, (r_ki, d, de) in zip(nbrs, geo, strict=True):
        if d < TINY:
            continue
        n = r_ki / d
        if nb.is_b:
            if de <= p.d_c:
                pb.append((n, nb.ubound - gamma * (de - p.d_m)))
        elif de <= d_eps:
            w = max((de - p.d_m) / (d_eps - p.d_m), 0.0)
            share = 1.0 if nb.nc else p.epsilon_i
            v_k = nb.u * np.array([np.cos(nb.theta), np.sin(nb.theta)])
            pa.append((n, (1.0 - w) * share * np.dot(n, v_k) - w * p.u_max))
    v = nearest_np(vd, pb + pa, p.u_max)
    if v is None and pa:
        v = nearest_np(vd, pb, p.u_max)
    return v


def in_the_way_np(r, g, b, clear):
    """Whether the segment r -> g passes nearer than ``clear`` to b (as decide)."""
    s = g - r
    ss = float(np.dot(s, s))
    t = float(np.clip(np.dot(b - r, s) / ss, 0.0, 1.0)) if ss > TINY else 0.0
    return float(np.linalg.norm(r + s * t - b)) < clear


def decide_np(r, theta, goal, nbrs, p, rb, mem, coef, dcoef):
    """One control step: returns (u, ω, b, nc, jam, b_silent)."""
    u_max = p.u_max
    d_m, d_c = p.d_m, p.d_c
    d_eps = p.d_r - p.epsilon
    eta = np.array([np.cos(theta), np.sin(theta)])
    delta = r - goal.r
    dist_g = np.linalg.norm(delta)
    if mem.arrived:
        if dist_g > 2.0 * p.goal_radius:
            mem.arrived = False
            mem.returning = True
            mem.in_conflict = False
            mem.u_eps = None
            if np.dot(goal.p, delta) > 0.0:
                mem.aim = make_goal(goal.r[0], goal.r[1], np.arctan2(-delta[1], -delta[0]))
    elif dist_g <= p.goal_radius:
        mem.arrived = True
        mem.returning = False
        mem.aim = None
    elif mem.aim is None and np.dot(goal.p, delta) > 0.0:
        # ahead of the goal line: re-approach straight where the dipole's loop back is
        # long, or just past the goal (as decide)
        perp = abs(goal.p[0] * delta[1] - goal.p[1] * delta[0])
        if dist_g > 2.0 * perp or dist_g < 1.5:
            mem.aim = make_goal(goal.r[0], goal.r[1], np.arctan2(-delta[1], -delta[0]))
    elif mem.aim is not None and np.dot(mem.aim.p, delta) > 0.0:
        mem.aim = make_goal(goal.r[0], goal.r[1], np.arctan2(-delta[1], -delta[0]))
    if mem.aim is not None:
        goal = mem.aim
    u_c = 0.0 if mem.arrived else p.k_u * np.tanh(dist_g)

    if not nbrs:
        mem.vel = {}
        mem.home_dead = False
        mem.in_conflict = False
        mem.u_eps = None
        mem.band = set()
        mem.jammed = False
        mem.stall = 0.0
        mem.yield_t = 0.0
        mem.aside = 0.0
        if mem.tracks:
            track_np(mem, nbrs, rb.escape_horizon)  # out of view: older
        if u_c == 0.0:
            return 0.0, 0.0, False, False, False, False
        F, phi, phi_dot = field_np(r, u_c * eta, goal, [], [], p, coef, dcoef)
        if np.dot(F, F) > TINY:
            omega = -p.k_omega * wrap(theta - phi) + phi_dot
            if abs(omega) > p.omega_max:
                u_c, omega = turn_first_np(theta, phi, phi_dot, u_c, 0.0, p.k_omega, p.omega_max,
                                          p.rho)
            omega = np.clip(omega, -p.omega_max, p.omega_max)
        else:
            omega = 0.0
        return u_c, omega, False, False, False, False

    geo = []
    d_min = np.inf
    n_b = 0
    true_b = False  # a class-B that is not a silent class-A
    blocked = False  # a standing silent body nearer than d_m + margin - goal_radius to the goal
    dead_near = False  # a standing silent body within d_c of us and of the goal (as decide)
    dead_seen = False  # ... one in view, within d_c of the goal
    dead_de, dead_r = np.inf, None  # the nearest of them
    mu = False
    mu_b = False  # µ from a true class-B somewhere, not only silent class-A (the swirl's gate)
    for nb in nbrs:
        r_ki = r - nb.r
        d = np.linalg.norm(r_ki)
        de = d - rb.margin - (nb.ubound * nb.age if rb.inflate else 0.0)
        d_min = min(d_min, de)
        if nb.is_b:
            n_b += 1
            true_b = true_b or not nb.silent
            if nb.silent and abs(nb.u) < 0.01 and np.linalg.norm(nb.r - goal.r) <= d_c:
                dead_seen = True
                dead_near = dead_near or de <= d_c
                if de < dead_de:
                    dead_de, dead_r = de, nb.r
            blocked = blocked or (nb.silent and abs(nb.u) < 0.01
                                  and float(np.sum((nb.r - goal.r) ** 2))
                                  < (d_m + rb.margin - p.goal_radius) ** 2)
        elif nb.b:
            mu = True
            mu_b = mu_b or not nb.b_silent
        geo.append((r_ki, d, de))
    b_flag = n_b > 0

    if mem.in_conflict:
        if d_min > d_c + p.hysteresis:
            mem.in_conflict = False
            mem.u_eps = None
    elif d_min <= d_c:
        mem.in_conflict = True
        mem.u_eps = u_c
        mem.best = dist_g
        mem.jam = 0.0
    u_eps = mem.u_eps if mem.u_eps is not None else u_c
    if mem.returning and u_eps < u_c and not true_b:
        u_eps = u_c  # pushed off its goal: held no lower than u_c (as decide)
    if mem.in_conflict and not mem.arrived and not blocked:
        if dist_g < mem.best - 0.1:
            mem.best = dist_g
            mem.jam = 0.0
        else:
            mem.jam += mem.period
    else:
        mem.jam = 0.0
    mem.jammed = (mem.in_conflict and not mem.arrived and not blocked
                  and (mem.jammed or mem.jam >= p.jam_time))
    # the stall clock, through 2 s out of d_c (as decide)
    if mem.arrived or blocked:
        mem.stall = 0.0
    elif mem.in_conflict:
        mem.stall_out = 0.0
        if mem.stall == 0.0 or dist_g < mem.stall_best - 0.1:
            mem.stall_best = dist_g
            mem.stall = mem.period if mem.stall == 0.0 else 0.0
        else:
            mem.stall += mem.period
    elif mem.stall > 0.0:
        mem.stall_out += mem.period
        if mem.stall_out > 2.0 or dist_g < mem.stall_best - 0.1:
            mem.stall = 0.0
        else:
            mem.stall += mem.period

    # stepping aside for a jammed class-A neighbour within d_c (as decide)
    jammed_near = [nb.name for nb, (_r, _d, de) in zip(nbrs, geo, strict=True)
                   if not nb.is_b and nb.jam and de <= d_c]
    # ... and, parked, out of the way of one busy with a class-B closing in, not with
    # silent class-A alone (as decide)
    busy = [r_ki for nb, (r_ki, d, de) in zip(nbrs, geo, strict=True)
            if not nb.is_b and nb.b and not nb.b_silent and de <= d_c
            and np.dot(r_ki, nb.u * np.array([np.cos(nb.theta), np.sin(nb.theta)])) > 0.02 * d]
    busy_near = bool(busy)
    busy_ahead = any(np.dot(r_ki, eta) <= 0.0 for r_ki in busy)
    yielding = False
    resting = mem.aside_rest > 0.0  # gave up stepping aside, pinned (as decide)
    if resting:
        mem.aside_rest -= mem.period
    if (busy_near and not b_flag and not true_b and p.yield_speed > 0.0
            and (mem.arrived or dist_g < 0.3 or blocked)):
        mem.yield_t = 1.0
        yielding = True
    elif (mem.yield_t > 0.0 or mem.arrived or dist_g < 0.3 or blocked
            or (mem.stall >= 2.0 * p.jam_time and jammed_near and min(jammed_near) < mem.owner)):
        if jammed_near and not resting and not true_b and p.yield_speed > 0.0:
            mem.yield_t = 1.0
            yielding = True
        elif mem.yield_t > 0.0:
            mem.yield_t -= mem.period
            yielding = mem.yield_t > 0.0
    if yielding:
        # pinned: not moved PIN_MOVE in PIN_TIME of stepping aside (as decide)
        if mem.aside == 0.0 or mem.aside_pin is None:
            mem.aside_pin = (r.copy(), 0.0)
        at, t_at = mem.aside_pin
        if mem.aside + mem.period - t_at >= PIN_TIME:
            if np.linalg.norm(r - at) < PIN_MOVE:
                yielding = False
                mem.yield_t = 0.0
                mem.aside_rest = PIN_REST
            else:
                mem.aside_pin = (r.copy(), mem.aside + mem.period)
    mem.aside = mem.aside + mem.period if yielding else 0.0
    if yielding:
        mem.jam = 0.0
        mem.jammed = False
        mem.stall = 0.0

    bounds = []
    new_band = set()
    n_closing_b = 0
    b_bound = False
    for nb, (r_ki, d, de) in zip(nbrs, geo, strict=True):
        jk = np.dot(r_ki, eta)
        if nb.is_b:
            if de > d_c:
                continue
            eta_k = np.array([np.cos(nb.theta), np.sin(nb.theta)])
            if np.dot(r_ki, nb.u * eta_k) > 0.02 * d:
                n_closing_b += 1
            if abs(jk) < TINY:
                continue
            b_bound = True
            u_s = np.clip(nb.ubound * d_c / jk, -u_max, u_max)  # (25), saturated first
            w = max((de - d_m) / (d_c - d_m), 0.0)
            v = u_c * w + u_s * (1.0 - w)
            lev = 0
        else:
            limit = d_eps + p.hysteresis if (p.hysteresis > 0.0 and nb.id in mem.band) else d_eps
            if de > limit:
                continue
            new_band.add(nb.id)
            if abs(jk) < TINY:
                continue
            lev = 1 if nb.nc else 2
            share = 1.0 if nb.nc else p.epsilon_i
            eta_k = np.array([np.cos(nb.theta), np.sin(nb.theta)])
            u_s = share * nb.u * np.dot(r_ki, eta_k) / jk  # (24)
            w = np.clip((de - d_m) / (d_eps - d_m), 0.0, 1.0)
            v = (u_eps if jk < 0.0 else -u_max) * w + u_s * (1.0 - w)
        v = np.clip(v, -u_max, u_max)
        wgt = (abs(jk) / d if d > TINY else 1.0) / (max(de - d_m, 0.0) + 0.05)
        bounds.append((jk < 0.0, v, lev, wgt))
    if p.hysteresis > 0.0:
        mem.band = new_band

    if b_flag:
        case = "d" if mu else "b"
    elif mu:
        case = "c"
    else:
        case = "a"
    nominal = (0.0 if mem.arrived or (blocked and not true_b)
               else (u_eps if mem.in_conflict else u_c))
    if yielding:
        nominal = (p.yield_speed
                   if jammed_near or (busy_near and not busy_ahead and not b_flag) else 0.0)
    nc = case == "b"
    low, high = -u_max, u_max
    # two or more class-B closing, or one on a jammed agent (as decide)
    pincer = n_closing_b >= 2 or (n_closing_b == 1 and mem.jam >= p.jam_time)
    if bounds:
        uppers = [v for up, v, _l, _w in bounds if up]
        lowers = [v for up, v, _l, _w in bounds if not up]
        high = min([u_max, *uppers])
        low = max([-u_max, *lowers])
        if low > high:
            low = high = max_min(bounds, -u_max, u_max)
            for up, v, lev, _w in bounds:
                if lev > 0 and ((low > v + 1e-9) if up else (low < v - 1e-9)):
                    nc = True
            if pincer and b_bound:
                mem.escape = True
        u = np.clip(nominal, low, high)
        if case == "a" and u < 0.0:
            u = 0.0
    else:
        u = nominal
    u = np.clip(u, -u_max, u_max)

    swirl = p.swirl if mem.jam >= p.jam_time and not (true_b or mu_b) else 0.0
    if rb.escape_horizon > 0.0 and (n_b or mem.tracks):
        track_np(mem, nbrs, rb.escape_horizon)
    plan = None
    going = pincer
    if mem.escape and rb.escape_horizon > 0.0 and (going or (n_closing_b == 1
                                                             and mem.plan is not None)):
        tn, tg = with_tracks_np(mem, nbrs, geo, r, p.R_c)
        if not going:  # one class-B closing: go on while the way to the goal closes
            a = np.arctan2(goal.r[1] - r[1], goal.r[0] - r[0])
            going = plan_clear_np(tn, tg, theta, a, u_max, p, rb.escape_horizon,
                                  rb.margin)[0] < 0.0
    if not (mem.escape and going):
        esc = None
    elif rb.escape_horizon > 0.0:
        g = -delta / dist_g if dist_g > 0.0 else np.zeros(2)
        esc, plan = escape_plan_np(tn, tg, theta, p, rb.escape_horizon, rb.margin, g)
    else:
        esc = escape_np(nbrs, geo, p)
    mem.plan = None if plan is None else (esc, plan)
    back = False
    if esc is None:
        mem.escape = False
        # homing: near a clear goal, the goal term alone (as decide)
        home = ((dist_g < 0.3 or (mem.returning and dist_g < p.d_r))
                and not yielding and not true_b and not mem.arrived)
        # ... and past a dead robot, once jammed beside it near the goal (as decide)
        if not dead_seen or mem.arrived:
            mem.home_dead = False
        elif (dead_near and max(mem.jam, mem.stall) >= p.jam_time
              and not yielding and not true_b):
            mem.home_dead = True
        home = ((home or (mem.home_dead and not yielding and not true_b))
                and all(np.linalg.norm(nb.r - goal.r) >= p.d_m + 0.05
                        or (np.linalg.norm(nb.r - goal.r) >= p.d_m and not nb.jam
                            and not nb.silent and abs(nb.u) < 0.01)
                        for nb in nbrs
                        if not (mem.home_dead and nb.silent and abs(nb.u) < 0.01)))
        gb = np.linalg.norm(goal.r - dead_r) if dead_r is not None else np.inf
        if home and mem.home_dead and (gb < p.d_m + 0.05
                                       or in_the_way_np(r, goal.r, dead_r, p.d_m + 0.05)):
            # round the dead robot in the way, on the goal's side, at d_m + 0.25, or at
            # the goal's own radius for a goal on its d_m ring (as decide)
            ring = gb < p.d_m + 0.05
            hold = gb + 0.25 * min(dist_g / 0.5, 1.0) if ring else p.d_m + 0.25
            n = (r - dead_r) / np.linalg.norm(r - dead_r)
            t = np.array([-n[1], n[0]])
            if ring:  # the tangent scaled by the angle to the goal's bearing over 0.5 rad
                q = goal.r - dead_r
                t = t * np.clip(np.arctan2(n[0] * q[1] - n[1] * q[0], np.dot(n, q)) / 0.5,
                                -1.0, 1.0)
            elif np.dot(t, goal.r - r) < 0.0:
                t = -t
            t = t - 2.0 * (np.linalg.norm(r - dead_r) - hold) * n
            way = t / np.linalg.norm(t) if np.linalg.norm(t) > TINY else None
        else:
            way = None
        if way is not None:
            F = way
            phi, phi_dot = np.arctan2(F[1], F[0]), 0.0
        elif home:
            F, phi, phi_dot = field_np(r, u * eta, goal, [], [], p, coef, dcoef)
        else:
            geo_f = (out_of_the_way_np(geo, nbrs, d_c)
                     if yielding and jammed_near and mem.aside >= ASIDE_OFF else geo)
            F, phi, phi_dot = field_np(r, u * eta, goal, nbrs, geo_f, p, coef, dcoef, swirl,
                                       not yielding)
    else:
        back = np.cos(theta - esc) < 0.0
        if back:
            esc = wrap(esc + np.pi)
        if plan is not None:
            # the plan's speed once the heading is within 0.35 rad of it, bounds or not;
            # 0 within the bounds while it turns (as decide)
            sp = plan if abs(wrap(esc - theta)) < 0.35 else 0.0
            u = np.clip(0.0, low, high) if sp == 0.0 and low < high else (-sp if back else sp)
        elif low < high:
            u = np.clip(-nominal if back else nominal, low, high)  # the speed follows it
        phi, phi_dot = esc, 0.0
        F = np.array([np.cos(esc), np.sin(esc)])
    # the plane choice (as decide), once information older than plane_age was seen
    # while class-B are near
    if not n_b:
        mem.stale = False
    elif rb.plane_gamma > 0.0 and b_bound and not mem.stale:
        mem.stale = any(nb.age >= rb.plane_age for nb in nbrs)
    # (not while the escape plans: the plan chose the velocity)
    if rb.plane_gamma > 0.0 and b_bound and mem.stale and plan is None and np.dot(F, F) > TINY:
        v = plane_np((-nominal if back else nominal) * F / np.linalg.norm(F), nbrs, geo, p,
                     rb.plane_gamma)
        sp = np.linalg.norm(v) if v is not None else 0.0
        if sp > 1e-6:
            uq = np.dot(v, eta)
            if uq < 0.0 and u < 0.0:
                v = -v  # already reversing: go on reversing into it
            phi, phi_dot = np.arctan2(v[1], v[0]), 0.0
            F = v / sp
            if low <= high:
                u = np.clip(uq, low, high)
    if u == 0.0 and ((blocked and not true_b) or (mem.arrived and not mem.in_conflict)):
        omega = 0.0
    elif np.dot(F, F) > TINY:
        b_near = any(nb.is_b and de <= d_c for nb, (_r, _d, de) in zip(nbrs, geo, strict=True))
        k_w = max(p.k_omega, p.k_omega_b) if b_near else p.k_omega
        nf = np.linalg.norm(F)
        if p.phi_dot_fade > 0.0 and nf < p.phi_dot_fade:
            phi_dot *= nf / p.phi_dot_fade  # φ̇ faded where the blend nearly cancels
        omega = -k_w * wrap(theta - phi) + phi_dot
        if plan is not None:
            omega = -wrap(theta - phi) / mem.period  # the planned escape turns as planned
        if abs(omega) > p.omega_max and not n_b:
            u, omega = turn_first_np(theta, phi, phi_dot, u, max(low, 0.0), k_w, p.omega_max,
                                     p.rho)
    else:
        omega = 0.0
    omega = np.clip(omega, -p.omega_max, p.omega_max)
    if rb.guard_horizon > 0.0 and any(nb.is_b and de <= d_c
                                      for nb, (_r, _d, de) in zip(nbrs, geo, strict=True)):
        V = np.array([nb.u * np.array([np.cos(nb.theta), np.sin(nb.theta)]) for nb in nbrs])
        if rb.guard_reversals:
            # a class-A neighbour that reversed since the last period: the mean of the two
            prev, mem.vel = mem.vel, {nb.id: V[k].copy() for k, nb in enumerate(nbrs)
                                      if not nb.is_b}
            for k, nb in enumerate(nbrs):
                if not nb.is_b and nb.id in prev and np.dot(V[k], prev[nb.id]) < 0.0:
                    V[k] = 0.5 * (V[k] + prev[nb.id])
        g = guard_np(theta, u, omega, V, geo, p, rb, mem.period)
        if g is not None:
            u, omega = g
    else:
        mem.vel = {}
    # jammed within 0.3 m of the goal on stale information: not said (as decide)
    quiet = dist_g < 0.3 and any(nb.age >= rb.plane_age for nb in nbrs)
    return u, omega, b_flag, nc, mem.jammed and not quiet, b_flag and not true_b


def guard_np(theta, u, omega, V, geo, p, rb, period):
    """decide's guard, over the whole grid at once: each candidate (u, ω) held for a
    period (the chord of its arc), then straight on to the horizon, every neighbour at
    its velocity ``V`` (N, 2); the command is kept unless it comes within d_m + 0.02 m, else
    the candidate with the most clearance (capped at 0.05 m), nearest the command."""
    H = rb.guard_horizon
    T = min(period, H)
    floor = p.d_m + rb.margin
    us = np.array([-1.0, -0.5, 0.0, 0.5, 1.0]) * p.u_max
    ws = np.array([-1.0, -0.5, 0.0, 0.5, 1.0]) * p.omega_max
    U = np.concatenate([[u], np.repeat(np.append(us, u), 6)])  # the command first
    W = np.concatenate([[omega], np.tile(np.append(ws, omega), 6)])
    h1 = theta + 0.5 * W * T
    h2 = theta + W * T
    v1 = np.stack([U * np.cos(h1), U * np.sin(h1)], axis=1)[:, None, :]  # (C, 1, 2)
    v2 = np.stack([U * np.cos(h2), U * np.sin(h2)], axis=1)[:, None, :]
    R = np.array([r for r, _d, _de in geo])[None, :, :]  # (1, N, 2): r_i − r_k

    def nearest(r0, w, length):
        ww = np.sum(w * w, axis=2)
        t = np.where(ww > 1e-12, -np.sum(r0 * w, axis=2) / np.where(ww > 1e-12, ww, 1.0), 0.0)
        t = np.clip(t, 0.0, length)[:, :, None]
        return np.sum((r0 + w * t) ** 2, axis=2)

    w1 = v1 - V[None, :, :]
    m = np.minimum(nearest(R, w1, T), nearest(R + w1 * T, v2 - V[None, :, :], H - T))
    clear = np.minimum(np.sqrt(m.min(axis=1)) - floor, 0.05)
    if clear[0] >= 0.02:
        return None
    cost = np.abs(U - u) / p.u_max + np.abs(W - omega) / p.omega_max
    grid = clear[1:]
    top = grid.max()
    if top <= clear[0]:
        return None
    k = np.flatnonzero(grid == top)
    k = k[np.argmin(cost[1:][k])]  # nearest the command; the first of equals
    return float(U[1 + k]), float(W[1 + k])


def simulate_numpy(sc: Scenario, trace: list | None = None) -> dict:
    """Run ``sc`` to its duration; returns wall time, steps and the safety figures.

    ``trace``, if given, receives ``(t, positions (N, 2), headings (N,))`` after
    every integration step (used to compare whole runs with ``simulate``).
    """
    if sc.obstacles or sc.faults:
        raise ValueError("the numpy baseline covers scenarios without obstacles and faults")
    ch = sc.channel
    if ch.delay or ch.jitter or ch.loss or ch.burst is not None or \
            (ch.range is not None and ch.range != sc.params.R_c):
        raise ValueError("the numpy baseline covers a perfect channel only")
    wall0 = time.perf_counter()
    p = sc.params
    rb = sc.robust
    agents = sc.agents
    n = len(agents)
    is_a = np.array([a.cls == "A" for a in agents])
    a_idx = np.nonzero(is_a)[0]
    pos = np.array([a.start[:2] for a in agents], dtype=float)
    th = np.array([a.start[2] for a in agents], dtype=float)
    ctrl = np.zeros((n, 2))
    for k, a in enumerate(agents):
        if a.cls == "B":
            ctrl[k] = (a.speed, a.turn_rate)
    goals = {k: make_goal(*agents[k].goal) for k in a_idx}
    mems = {k: MemNp(period=sc.sim.control_period, owner=agents[k].id) for k in a_idx}
    coef = bump_coefficients(p.d_r, p.d_c)
    dcoef = np.polyder(coef)
    dt = sc.sim.dt
    cp = sc.sim.control_period
    n_sub = max(1, round(cp / dt))
    n_steps = max(1, round(sc.sim.duration / cp))
    aa = np.triu(is_a[:, None] & is_a[None, :], 1)
    ab = np.triu(is_a[:, None] ^ is_a[None, :], 1)
    min_aa = np.inf
    min_ab = np.inf

    def all_pairs(pos):
        diff = pos[:, None, :] - pos[None, :, :]
        return np.linalg.norm(diff, axis=-1)

    D = all_pairs(pos)
    if aa.any():
        min_aa = min(min_aa, D[aa].min())
    if ab.any():
        min_ab = min(min_ab, D[ab].min())
    inbox = []
    steps = 0
    t = 0.0
    for step in range(n_steps):
        now = step * cp
        for rcv, snd, msg in inbox:
            mems[rcv].heard[snd] = msg
        inbox = []
        decided = []
        for i in a_idx:
            mem = mems[i]
            near = np.nonzero(D[i] <= p.R_c)[0]
            near = near[near != i]
            nbrs = []
            seen_now = {}
            for j in near:
                if not is_a[j]:
                    nbrs.append(NbInfo(j, pos[j].copy(), th[j], ctrl[j, 0], 0.0, True, False,
                                       False, agents[j].speed))
                    continue
                h = mem.heard.get(j)
                age_h = now - h[0] if h is not None else np.inf
                if h is not None and age_h <= rb.stale_timeout:
                    # speed sensed, flags from the message (as build_neighbours); past
                    # trust_age its cooperation is not counted on
                    nbrs.append(NbInfo(j, pos[j].copy(), th[j], ctrl[j, 0], max(age_h, 0.0),
                                       False, h[2], h[3] or age_h > rb.trust_age, p.u_max,
                                       h[3], h[4], agents[j].id, b_silent=h[5]))
                    continue
                since = mem.seen.get(j, now)
                seen_now[j] = since
                silent = now - since
                if silent > rb.stale_timeout:
                    ub = min(p.u_max, abs(ctrl[j, 0]) + rb.silent_margin)
                    nbrs.append(NbInfo(j, pos[j].copy(), th[j], ctrl[j, 0], 0.0, True, False,
                                       False, ub, silent=True))
                else:
                    # not heard yet: not counted on to cooperate (nc), as build_neighbours
                    nbrs.append(NbInfo(j, pos[j].copy(), th[j], ctrl[j, 0], silent, False,
                                       False, True, p.u_max))
            mem.seen = seen_now
            if rb.infer_nc:
                # a class-A with a class-B within its own R_c is busy with it
                bs = [nb.r for nb in nbrs if nb.is_b]
                for nb in nbrs:
                    if not nb.is_b and not nb.nc and any(
                            np.linalg.norm(nb.r - rb_) <= p.R_c for rb_ in bs):
                        nb.nc = True
            u, omega, b, nc, jam, bs = decide_np(pos[i], th[i], goals[i], nbrs, p, rb, mem,
                                                 coef, dcoef)
            decided.append((i, u, omega, b, nc, jam, bs, near))
        steps += len(decided)
        for i, u, omega, b, nc, jam, bs, near in decided:
            ctrl[i, 0] = np.clip(u, -p.u_max, p.u_max)
            ctrl[i, 1] = np.clip(omega, -p.omega_max, p.omega_max)
            for j in near:
                if is_a[j]:
                    inbox.append((j, i, (now, u, b, nc, jam, bs)))
        for _ in range(n_sub):
            u = ctrl[:, 0]
            dth = ctrl[:, 1] * dt
            half = 0.5 * dth
            small = np.abs(dth) < 1e-9
            factor = np.where(small, 1.0, np.sin(half) / np.where(small, 1.0, half))
            mid = th + half
            pos = pos + (u * dt * factor)[:, None] * np.stack([np.cos(mid), np.sin(mid)], axis=1)
            th = wrap(th + dth)
            t += dt
            if trace is not None:
                trace.append((t, pos.copy(), th.copy()))
            D = all_pairs(pos)
            if aa.any():
                min_aa = min(min_aa, D[aa].min())
            if ab.any():
                min_ab = min(min_ab, D[ab].min())
    goal_xy = np.array([agents[k].goal[:2] for k in a_idx])
    final = np.linalg.norm(pos[a_idx] - goal_xy, axis=1)
    converged = int((final <= sc.sim.goal_tolerance).sum())
    return {"wall_time": time.perf_counter() - wall0, "control_steps": steps,
            "min_distance": {"AA": float(min_aa) if math.isfinite(min_aa) else None,
                             "AB": float(min_ab) if math.isfinite(min_ab) else None},
            "converged": converged, "n_a": len(a_idx)}
