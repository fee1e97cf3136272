"""The per-agent decision function: Section V's coordination protocol for one
class-A agent, computed only from what that agent knows.

``decide`` is the single copy of the protocol. The agent process calls it once
per control period with what it has received over Zenoh; the in-process
simulator calls it for every agent with what the simulated channel delivered.
``build_neighbours`` turns that raw knowledge (sensed bodies, last state heard
from each class-A agent, and their ages) into the neighbour list ``decide``
takes, applying the stale-information rules of ``docs/reliability.md``.

Readings of the paper taken here (details in ``docs/protocol.md``):
- η in the safety terms (22)–(25) is the actual heading θ, not the field
  direction φ: the body moves along θ, so that is what the distance derivative
  depends on.
- The speed law (23) uses the band [d_m, d_ε] for class-A terms and [d_m, d_c]
  for class-B terms; u_iε is held from the moment the agent enters a conflict
  (some neighbour within d_c) until it leaves it.
- φ̇ is analytic: the time derivative of F*_i along the agent's own motion and
  the neighbours' motion (sensed speed and heading in world mode, received in
  field mode).

Everything here is plain-Python float arithmetic on purpose: with a handful of
neighbours it is several times faster than numpy on 2-vectors. The hottest loops
(the guard's and the escape plan's predictions, the squeeze's max-min, the field's
neighbour terms, the guard's view of reversals, the speed law's pass over the
neighbours) also exist compiled, in
``protocol/_fast.c``, bit for bit these functions: decide calls that kernel where the
install built it (``kernel()``, ``set_kernel``, ``ZFLEET_KERNEL``), these otherwise;
the bottom of this file binds them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import NamedTuple

from protocol.fields import TINY, AgentBump, ObstacleGeom, obstacle_axis, static_plan, wrap
from protocol.params import Params, Robust

__all__ = [
    "CASES",
    "KERNELS",
    "Decision",
    "Goal",
    "Heard",
    "Memory",
    "Neighbour",
    "Sensed",
    "brake",
    "build_neighbours",
    "decide",
    "field_and_rate",
    "kernel",
    "kernel_built",
    "kernel_from_env",
    "set_kernel",
]

# Names of the branches of (23), plus the two regimes outside any conflict.
CASES = ("free", "conflict", "a", "b", "c", "d")
_FREE, _CONFLICT, _A, _B, _C, _D = range(6)





class Goal(NamedTuple):
    """An agent's goal pose, with the unit vector p_g of (8) precomputed."""

    x: float  # m
    y: float  # m
    theta: float  # rad
    px: float  # cos θ_g
    py: float  # sin θ_g

    @staticmethod
    def make(x: float, y: float, theta: float) -> Goal:
        return Goal(x, y, theta, math.cos(theta), math.sin(theta))


class Neighbour(NamedTuple):
    """One neighbour as the decision function sees it."""

    id: str
    x: float  # m, its position (sensed now, or as received and dead-reckoned in field mode)
    y: float  # m
    theta: float  # rad, its heading
    u: float  # m/s, its linear speed (sensed; received in field mode; 0 if unknown)
    age: float  # s, age of the information behind this estimate
    is_b: bool  # class-B (or a class-A agent treated as one because it went silent)
    b: bool  # its reported flag b_k (class-A only)
    nc: bool  # it announced it is not cooperating (in case (23b), or squeezed)
    ubound: float  # m/s, bound on its speed: u_o for class-B, u_max for class-A
    infl: float = 0.0  # m, how much nearer it may really be (stale information)
    # Its own last message said nc: it is busy with a class-B or squeezed, and will
    # not turn away for us either, so its node weighs k_b in the field (19).
    busy: bool = False
    # A class-A body treated as class-B because it fell silent (is_b is set too):
    # a failed robot, or a live one whose messages are not getting through.
    silent: bool = False
    # Its last message said it is jammed (Params.jam_time): a parked agent steps
    # aside for it (Params.yield_speed).
    jam: bool = False
    # Its b comes from silent class-A bodies alone (no true class-B in its view): it
    # still sets µ (the speed law), but does not hold off the swirl (decide).
    b_silent: bool = False


class Sensed(NamedTuple):
    """A body reported by onboard sensing (Assumption 1)."""

    id: str
    x: float  # m
    y: float  # m
    theta: float  # rad
    speed: float  # m/s, measured signed speed along θ (the world senses it exactly)
    is_b: bool
    t: float  # s, time of the measurement


class Heard(NamedTuple):
    """The latest state received from a class-A agent (Assumptions 2 and 5)."""

    t: float  # s, sender's time stamp
    x: float  # m
    y: float  # m
    theta: float  # rad
    u: float  # m/s
    b: bool
    nc: bool = False  # not cooperating with class-A neighbours
    jam: bool = False  # jammed: asks parked neighbours to step aside
    b_silent: bool = False  # its b comes from silent class-A bodies alone
    late: bool = False  # it reached us after it was sent: the channel delays it


class Memory:
    """What an agent carries from one control period to the next."""

    __slots__ = ("aim", "arrived", "aside", "aside_pin", "aside_rest", "band", "best",
                 "detour", "detour_t", "detours", "escape", "home_dead", "in_conflict", "jam",
                 "jammed", "n_blocked", "n_detour",
                 "n_dropped", "n_escape", "n_guard", "n_plane", "n_sat_omega", "n_sat_safe",
                 "n_sat_u", "n_yield", "orbit", "orbit_best", "owner", "period", "plan",
                 "returning", "seen", "stale", "stall", "stall_best", "stall_out", "stuck",
                 "stuck_best", "tracks", "u_eps", "vel", "yield_t")

    def __init__(self, period: float = 0.05, owner: str = "") -> None:
        if not (isinstance(period, (int, float)) and 0.0 < period < math.inf):
            raise ValueError(f"Memory: period must be a finite number of seconds > 0, "
                             f"got {period!r}")
        self.period = period  # s, the control period: how much time one call stands for
        # the agent's id: of two jammed agents the one with the larger id steps aside
        self.owner = owner
        self.u_eps: float | None = None  # m/s, u_ic held since entering the conflict zone
        self.in_conflict = False
        self.arrived = False  # latched at the goal (see Params.goal_radius)
        self.aim: Goal | None = None  # re-approach direction after being pushed off the goal
        # pushed off the goal after arriving, and not back yet: homes from d_r (decide)
        self.returning = False
        self.band: set[str] = set()  # neighbours inside the safe-speed band (hysteresis only)
        self.n_sat_u = 0  # control periods in which |u| was clipped to u_max
        self.n_sat_omega = 0  # ... |ω| clipped to ω_max
        self.n_sat_safe = 0  # safe speeds (24)/(25) whose denominator blew up
        self.n_dropped = 0  # control periods squeezed: the bounds could not all be met
        self.seen: dict[str, float] = {}  # class-A bodies sensed but not heard: since when
        self.escape = False  # squeezed by two or more closing class-B: steering out (decide)
        # the escape's last plan (direction, rad; speed, m/s): _escape_plan's warm start
        self.plan: tuple[float, float] | None = None
        self.n_escape = 0  # control periods spent escaping
        self.n_plane = 0  # control periods steered by the plane choice (Robust.plane_gamma)
        self.n_guard = 0  # control periods whose command the guard replaced (Robust.guard_horizon)
        # information at least Robust.plane_age old seen since a class-B came within R_c
        self.stale = False
        self.best = math.inf  # m, nearest to the goal so far in this conflict
        self.jam = 0.0  # s, in this conflict without progress (Params.jam_time)
        self.jammed = False  # jam reached jam_time in this conflict: broadcast until it ends
        # s without progress, like jam, but kept for _JAM_GRACE out of d_c: an agent
        # wobbling across a neighbour's d_c is stalled all along (the id rule of
        # stepping aside reads it)
        self.stall = 0.0
        self.stall_best = math.inf  # m, nearest to the goal since the stall began
        self.stall_out = 0.0  # s, since the last neighbour left d_c
        # s alone among obstacles within _ORBIT_REACH of the goal without progress, and
        # the nearest (m) it has been in that time (decide homes once it is jam_time).
        # Only leaving the reach resets them: time with neighbours or parked neither
        # counts nor clears, and homing that near the goal is what a pushed-off agent
        # wants anyway.
        self.orbit = 0.0
        self.orbit_best = math.inf
        self.yield_t = 0.0  # s, left of stepping aside for a jammed neighbour
        self.n_yield = 0  # control periods spent stepping aside
        self.aside = 0.0  # s, stepping aside without a break (decide's _out_of_the_way)
        # where it stood (m, m) and self.aside then (s): has stepping aside moved it?
        self.aside_pin: tuple[float, float, float] | None = None
        self.aside_rest = 0.0  # s left without stepping aside for jammed neighbours
        self.n_blocked = 0  # control periods waiting at a goal a silent body covers (decide)
        self.home_dead = False  # homing past a dead robot beside the goal (decide)
        # s among obstacles, with neighbours, without coming 0.1 m nearer the goal than
        # ever before (stepping aside does not stop it), and that nearest distance (m):
        # the detour's clock. Time alone does not count; progress restarts it, alone or
        # not, and being parked (arrived, when alone) clears it.
        self.stuck = 0.0
        self.stuck_best = math.inf
        # a waypoint steered to instead of the goal, out of a knot among obstacles (decide:
        # the detour), the time (s) it has left, how many were begun, and the control
        # periods spent on them
        self.detour: Goal | None = None
        self.detour_t = 0.0
        self.detours = 0
        self.n_detour = 0
        # each class-A neighbour's geo item of the last period (decide's per-neighbour
        # tuple: its velocity, m/s, at [4:6]), if the guard looked (Robust.guard_reversals)
        self.vel: dict[str, tuple] = {}
        # every class-B sensed in the last Robust.escape_horizon s (the pincer escape's plan
        # scores its ways out against those out of view too): where it was (m), its
        # velocity then (m/s), and how long ago that was (s)
        self.tracks: dict[str, tuple[float, float, float, float, float]] = {}

    def copy(self) -> Memory:
        """An independent copy, for a rollout (protocol.contingency). Its containers
        are copied one level: everything they hold is immutable."""
        m = _object_new(Memory)
        for name in Memory.__slots__:
            v = getattr(self, name)
            t = type(v)
            if t is dict or t is set:
                v = v.copy()
            setattr(m, name, v)
        return m


class Decision(NamedTuple):
    """What ``decide`` returns: the control, what to broadcast, and diagnostics."""

    u: float  # m/s
    omega: float  # rad/s
    b: bool  # broadcast: N_iB ≠ ∅
    mu: bool  # µ_i
    nc: bool  # broadcast: i is not cooperating with class-A neighbours this period
    phi: float  # rad, direction of F*_i
    case: int  # index into CASES
    n_a: int  # class-A neighbours used
    n_b: int  # class-B neighbours used (including silent class-A)
    d_min: float  # m, smallest effective (inflated) distance to a neighbour, inf if none
    # broadcast: jammed in this conflict (parked neighbours step aside); not said within
    # _YIELD_NEAR of the goal while some neighbour's information is robust.plane_age old
    jam: bool = False
    # broadcast: b is set by silent class-A bodies alone (none of them a true class-B)
    b_silent: bool = False


# Decision(...) without the Python-level NamedTuple.__new__ (decide's hot paths).
_tuple_new = tuple.__new__
_object_new = object.__new__


def build_neighbours(now: float, x: float, y: float, params: Params, robust: Robust,
                     heard: Mapping[str, Heard], sensed: Iterable[Sensed] | None = None,
                     b_speed: Mapping[str, float] | None = None, self_id: str = "",
                     memory: Memory | None = None) -> list[Neighbour]:
    """Merge sensing and communication into the neighbour list of agent ``self_id``.

    World mode (``sensed`` given): a body's pose and speed come from sensing.
    A class-A body's flags (b, nc) come from its last message, and its distance is
    inflated by a share of u_max × that message's age (for a body seen standing that
    said it stood, on a channel that delays, × one control period at most).

    A class-A body that is sensed but has been silent longer than
    ``robust.stale_timeout`` is treated as class-B, bounded by its sensed speed
    plus ``robust.silent_margin`` (at most u_max); the silence is counted from when its
    last message was sent, or from when it came into view if that is later
    (``memory.seen``), so a body that has just come into range is not declared
    failed before it had a chance to be heard; meanwhile its sensed speed and
    the age since it came into view stand in for its message, and it is not
    counted on to cooperate (nc).

    Field mode (``sensed`` is None): poses come from the messages themselves,
    dead-reckoned forward by their age when ``robust.predict`` is set; a silent
    agent is simply out of view. Only bodies within R_c are neighbours.
    """
    rc2 = params.R_c * params.R_c
    timeout = robust.stale_timeout
    trust_age = robust.trust_age
    comm_share = robust.comm_inflation
    u_max = params.u_max
    new = _tuple_new  # Neighbour(...) without NamedTuple's Python-level __new__: every field
    out: list[Neighbour] = []
    if sensed is not None:
        seen = memory.seen if memory is not None else None
        seen_now: dict[str, float] | None = {} if seen is not None else None
        # (unpacked once: cheaper than reading a NamedTuple's fields by name)
        for sid, sx, sy, sth, sspeed, sis_b, s_t in sensed:
            if sid == self_id:
                continue
            dx = sx - x
            dy = sy - y
            if dx * dx + dy * dy > rc2:
                continue
            age_s = now - s_t if now > s_t else 0.0
            if sis_b:
                ub = u_max if b_speed is None else b_speed.get(sid, u_max)
                out.append(new(Neighbour, (sid, sx, sy, sth, sspeed, age_s, True, False,
                                           False, ub, ub * age_s, False, False, False, False)))
                continue
            # Silence is counted from the later of its last message and the
            # moment it came into view (continuously sensed since).
            in_view = now
            if seen is not None:
                in_view = seen.get(sid, now)
                seen_now[sid] = in_view
            h = heard.get(sid)
            last = h.t if h is not None else -math.inf
            silent = now - (last if last > in_view else in_view)
            if silent > timeout:
                # Silent but sensed: to everyone else it is exactly a class-B agent.
                # Its speed bound: what it is seen doing (plus silent_margin, 0 by
                # default), not u_max: a dead robot stands still, and a cut-off live
                # one still senses us and avoids us on its own. The bound is re-read
                # from sensing every period. With 0.2 m/s on a standing body, (25)
                # kept agents 0.25 m off goals 1.1-1.2 m from a dead robot for good
                # (docs/reliability.md).
                ub = min(u_max, abs(sspeed) + robust.silent_margin)
                out.append(new(Neighbour, (sid, sx, sy, sth, sspeed, age_s, True, False,
                                           False, ub, ub * age_s, False, True, False, False)))
            elif h is not None and now - h.t <= timeout:
                # The pose and speed are sensed now; what is old is its flags and
                # what it meant to do next. Hedge by inflating distances by a share
                # of u_max × age, and past trust_age stop counting on its
                # cooperation (share 1). The speed is the sensed one, not the
                # message's: on time the two are the same (the message carries the
                # control the body is now seen executing), late the sensed one is
                # the newer. Measured on paper-20-classB over 80 impaired runs:
                # 37 violating runs with the message's speed, 24 with the sensed one.
                age_h = now - h.t
                hedge = age_h
                if h.late and -_STANDING < sspeed < _STANDING and -_STANDING < h.u < _STANDING \
                        and age_h <= trust_age and memory is not None and memory.period < age_h:
                    # Standing when it spoke and seen standing now, on a channel that
                    # delays: hedged for one control period, not the whole age. A
                    # standing body closes at B = 0, so its stale flags cannot change
                    # what (24) asks of us; only a start within the period can. Hedged
                    # for the whole 0.2-0.25 s, two agents whose goals were 0.82-0.86 m
                    # apart stopped short of them for good (docs/reliability.md §4.5).
                    # Seen standing alone is not enough: an agent escaping a pincer
                    # passes through u = 0 between its reversals, and capped then, a
                    # neighbour drove into it (crowd-kill 205 at 0.2 s / 30 %). Not on
                    # a channel that is on time: there a message is this old only when
                    # the ones after it were lost (to range, say), and capping that too
                    # broke d_m in 2 of 721 runs that keep it otherwise.
                    hedge = memory.period
                out.append(new(Neighbour, (sid, sx, sy, sth, sspeed, max(age_h, age_s),
                                           False, h.b, h.nc or age_h > trust_age, u_max,
                                           u_max * max(age_s, comm_share * hedge), h.nc, False,
                                           h.jam, h.b_silent)))
            else:
                # Just came into view and not heard yet: its sensed speed stands in, and
                # we do not count on its cooperation (nc: we take the whole pair) until
                # it has said something. A robot that died out of our range is such a
                # body for stale_timeout: counted on for half of (24), it let an agent
                # fleeing two class-B back into it (docs/reliability.md §2).
                age = max(silent, age_s)
                out.append(new(Neighbour, (sid, sx, sy, sth, sspeed, age, False, False,
                                           True, u_max, u_max * age, False, False, False, False)))
        if seen is not None:
            memory.seen = seen_now
        if robust.infer_nc:
            # A class-A neighbour with a class-B within its own R_c is in case
            # (23b) or (23d), whether or not its flag has reached us yet.
            bs = [(n.x, n.y) for n in out if n.is_b]
            if bs:
                for k, n in enumerate(out):
                    if not n.is_b and not n.nc:
                        for bx, by in bs:
                            if (n.x - bx) ** 2 + (n.y - by) ** 2 <= rc2:
                                out[k] = n._replace(nc=True)
                                break
        return out
    predict = robust.predict
    for nid, h in heard.items():
        if nid == self_id:
            continue
        age = now - h.t
        if age < 0.0:
            age = 0.0
        if age > timeout:
            continue
        hx, hy = h.x, h.y
        if predict and age > 0.0:
            hx += h.u * age * math.cos(h.theta)
            hy += h.u * age * math.sin(h.theta)
        dx = hx - x
        dy = hy - y
        if dx * dx + dy * dy > rc2:
            continue
        out.append(new(Neighbour, (nid, hx, hy, h.theta, h.u, age, False, h.b, h.nc, u_max,
                                   u_max * age, h.nc, False, h.jam, h.b_silent)))
    return out


def brake(theta: float) -> Decision:
    """The fallback when an agent misses its own deadline: stop, keep heading."""
    return Decision(0.0, 0.0, False, False, True, theta, _FREE, 0, 0, math.inf, False, False)


def decide(x: float, y: float, theta: float, goal: Goal, neighbours: Sequence[Neighbour],
           params: Params, robust: Robust, memory: Memory,
           obstacles: Sequence[ObstacleGeom] = (), bump: AgentBump | None = None) -> Decision:
    """One control step of agent i: speed law (23)–(25), field (19)–(21), steering (26).

    ``memory`` is updated in place (held u_iε, hysteresis state, saturation
    counters). ``bump`` caches the coefficients of (21); pass one built from
    ``params`` to save the work on every call.
    """
    dgx = x - goal.x
    dgy = y - goal.y
    dist_g = math.sqrt(dgx * dgx + dgy * dgy)
    if memory.arrived:
        if dist_g > 2.0 * params.goal_radius:
            # Pushed off the goal (a class-B ran through it, say). From ahead of
            # the goal the dipole (8) would send it round a loop of diameter
            # ‖δ‖²/|δ⊥|: re-approach along the straight bearing instead.
            memory.arrived = False
            memory.returning = True
            # u_iε held while parked would be 0 and hold it still for the
            # rest of the conflict: re-enter the conflict afresh instead.
            memory.in_conflict = False
            memory.u_eps = None
            if goal.px * dgx + goal.py * dgy > 0.0:
                memory.aim = Goal.make(goal.x, goal.y, math.atan2(-dgy, -dgx))
    elif dist_g <= params.goal_radius:
        memory.arrived = True
        memory.returning = False
        memory.aim = None
    elif memory.aim is None and goal.px * dgx + goal.py * dgy > 0.0:
        # Ahead of the goal line. From there the dipole (8) loops back to the
        # goal along a circle of diameter ‖δ‖²/|δ⊥|, unbounded as δ⊥ → 0.
        # Re-approach straight (arriving with another heading) when that loop
        # is more than _LOOP times the direct distance, or when the agent has
        # just overshot (passed beside its goal, pushed aside on its final
        # approach; not where obstacles' plan (17) owns the approach). Measured:
        # an agent 0.8 m past its goal drove 40 m away; a goal heading pointing
        # back at the start sent one round an 8 m loop at 0.075 m/s.
        perp = abs(goal.px * dgy - goal.py * dgx)
        if dist_g > _LOOP * perp or (dist_g < _OVERSHOOT and not obstacles):
            memory.aim = Goal.make(goal.x, goal.y, math.atan2(-dgy, -dgx))
    elif memory.aim is not None and memory.aim.px * dgx + memory.aim.py * dgy > 0.0:
        # Gone past the re-approach's own goal line (pushed aside on the way in, it
        # passed beside the goal): on that line's axis the dipole points straight
        # away, for good (measured: an agent 12 cm past its goal in a dense crossing
        # drove 22 m off). Re-approach from where it is.
        memory.aim = Goal.make(goal.x, goal.y, math.atan2(-dgy, -dgx))
    if memory.aim is not None:
        goal = memory.aim
    u_c = 0.0 if memory.arrived else params.k_u * math.tanh(dist_g)

    if not neighbours:
        # Nobody within R_c: (18) alone. Most calls in a sparse fleet end here.
        if memory.in_conflict:
            memory.in_conflict = False
            memory.u_eps = None
            memory.jam = 0.0
            memory.jammed = False
        memory.stall = 0.0
        memory.yield_t = 0.0
        memory.aside = 0.0
        if memory.home_dead:
            memory.home_dead = False  # the dead robot is out of view
        if obstacles:
            _stuck_clock(memory, dist_g, memory.arrived, False)  # alone: no count
            if memory.detour is not None:
                # out of everyone's range a detour goes on (it begins among neighbours,
                # and a 2 m one leaves their R_c within a second or so)
                goal, obstacles = _detour_step(x, y, dist_g, goal, obstacles, memory, params,
                                               memory.arrived or dist_g < _YIELD_NEAR)
        if memory.band:
            memory.band = set()
        if memory.tracks:
            _age_tracks(memory, neighbours, robust.escape_horizon)  # all out of view
        if u_c == 0.0:
            return _tuple_new(Decision, (0.0, 0.0, False, False, False, theta, _FREE, 0, 0,
                                         math.inf, False, False))
        ct = math.cos(theta)
        st = math.sin(theta)
        u_free = u_c
        if obstacles:
            u_c = _obstacle_cap(x, y, ct, st, u_c, obstacles, memory.period)
        # Homing among obstacles (as below with neighbours): near the goal, the goal
        # term alone. Inside an obstacle's blending zone the plan (17) swung round
        # a goal there, and a lone agent orbited it 0.2 m off for good. Farther off,
        # such an orbit is cut the same way once it has lasted jam_time without
        # coming nearer (obstacle field 27: 0.3-0.5 m off a goal 3 cm outside ϱ_Z, for
        # 170 s); the speed cap and the slide keep the obstacles either way.
        home = False
        if obstacles:
            if memory.detour is not None:
                # a detour leads away: the orbit clock starts afresh once it is over
                if memory.orbit_best != math.inf:
                    memory.orbit = 0.0
                    memory.orbit_best = math.inf
            else:
                home = dist_g < _home_radius(params)
                if dist_g < _ORBIT_REACH * params.rho:
                    if memory.orbit < params.jam_time:
                        if dist_g < memory.orbit_best - _ORBIT_PROGRESS * params.rho:
                            memory.orbit_best = dist_g
                            memory.orbit = 0.0
                        else:
                            memory.orbit += memory.period
                    home = home or memory.orbit >= params.jam_time
                elif memory.orbit_best != math.inf:
                    memory.orbit = 0.0
                    memory.orbit_best = math.inf
        fx, fy, phi, phi_dot = field_and_rate(x, y, u_c * ct, u_c * st, goal, (), params,
                                              () if home else obstacles, bump)
        if obstacles:
            fx, fy, phi, keep = _slide(x, y, fx, fy, phi, obstacles)
            phi_dot *= keep
        if fx * fx + fy * fy > TINY:
            omega = -params.k_omega * wrap(theta - phi) + phi_dot
            om = params.omega_max
            if omega > om or omega < -om:
                omega = om if omega > 0 else -om
                memory.n_sat_omega += 1
                u_c, omega = _turn_first(theta, phi, phi_dot, u_c, omega, 0.0,
                                         om * _TURN_RADIUS * params.rho, params.k_omega, om)
        else:
            phi = theta
            omega = 0.0
        if obstacles and omega:
            u_c = _end_heading_cap(x, y, theta, omega, memory.period, u_c, u_free, obstacles)
        if memory.vel:
            memory.vel = {}
        return _tuple_new(Decision, (u_c, omega, False, False, False, phi, _FREE, 0, 0, math.inf,
                                     False, False))

    # --- one pass over the neighbours: distances, sets N_iA / N_iB, flags b_i
    # and µ_i, and the safe speeds (24) and (25) as bounds on u ---------------
    # Each neighbour in its band constrains u_i through the sign of J = r_kiᵀη_i:
    # moving towards it (J < 0) the safe speed is an upper bound, moving away
    # (J > 0) a lower bound. When all bounds fit together, u is the nominal
    # speed clipped into them. When they do not (squeezed), u is the best
    # compromise of _max_min over all of them, and the agent announces it is
    # not cooperating (nc) if a class-A neighbour's bound is not met, so that
    # neighbour takes full responsibility (share 1 instead of ε_i) from the
    # next period on. (A strict priority of class-B bounds over class-A ones
    # was tried and measured worse: it pushed agents into chains of class-A
    # collisions.)
    #
    # The class-A bounds (24) need the held u_iε, which depends on d_min over
    # all neighbours (the conflict update below). A class-A bound only exists
    # with d_min ≤ its d_e ≤ lim, so when lim is inside the conflict switch the
    # update's outcome is known before the loop; otherwise (a hysteresis wider
    # than d_c − d_ε) d_min is found first.
    # (read here, not on entry: most calls take the lone path above, which needs none)
    d_m = params.d_m
    d_c = params.d_c
    d_eps = params.d_r - params.epsilon
    u_max = params.u_max
    hyst = params.hysteresis
    eps_i = params.epsilon_i
    inflate = robust.inflate
    margin = robust.margin
    ct = math.cos(theta)
    st = math.sin(theta)
    in_conflict = memory.in_conflict
    lim = d_eps + hyst if hyst > 0.0 else d_eps  # the farthest a class-A bound can be
    if lim <= (d_c + hyst if in_conflict else d_c):
        held = memory.u_eps
        u_eps = held if in_conflict and held is not None else u_c
    else:
        u_eps = _held_u_eps(x, y, neighbours, margin, inflate, memory, d_c, hyst, u_c)
    if memory.returning and u_eps < u_c and not any(nb[6] and not nb[12] for nb in neighbours):
        u_eps = u_c  # (held below u_c: see the conflict state below)
    reach_b = d_m + margin - params.goal_radius  # (arriving needs only goal_radius)
    band = memory.band if hyst > 0.0 else None
    # every class-B in view, as it is now (Memory.tracks: the pincer escape's plan)
    tracks = memory.tracks if robust.escape_horizon > 0.0 and not obstacles else None
    (geo, ups, los, low, high, a_low, a_high, n_b, mu, mu_b, d_min, b_bound, b_near, true_b,
     jam_near, jam_first, busy_near, busy_ahead, blocked, dead_near, dead_seen, dead_x,
     dead_y, n_sat, n_closing_b, age_max, new_band) = _speed_terms(
        neighbours, x, y, ct, st, goal.x, goal.y, d_m, d_c, d_eps, u_max, eps_i, margin,
        inflate, hyst, u_c, u_eps, reach_b, band, tracks)
    if n_sat:
        memory.n_sat_safe += n_sat
    if new_band is not None:
        memory.band = new_band
    b_flag = n_b > 0

    # --- held u_iε (value of u_ic on entering the conflict zone) -------------
    # With it, "jammed": in the conflict and no nearer the goal for jam_time (the
    # swirl below). Parked at the goal is not jammed.
    if in_conflict:
        if d_min > d_c + hyst:
            memory.in_conflict = False
            memory.u_eps = None
            memory.jam = 0.0
            memory.jammed = False
        elif memory.arrived or blocked:
            memory.jam = 0.0
            memory.jammed = False
        elif dist_g < memory.best - _JAM_PROGRESS:
            memory.best = dist_g
            memory.jam = 0.0
        else:
            memory.jam += memory.period
            if memory.jam >= params.jam_time:
                memory.jammed = True
    elif d_min <= d_c:
        memory.in_conflict = True
        memory.u_eps = u_c
        memory.best = dist_g
        memory.jam = 0.0 if memory.arrived or blocked else memory.period
    # The stall clock goes on through _JAM_GRACE out of d_c: an agent stalled at the
    # edge of a neighbour's d_c crosses it every second or so, and its jam restarted
    # each time never reached the id rule's 2 × jam_time below (8 agents crossing 4
    # obstacles: a pair circling each other for 60 s, the one that should step aside
    # never jammed long enough). (Keeping jam itself, and so the broadcast flag, through
    # the grace had parked agents step aside for each other in turn: 20 agents, goals
    # 0.9 m apart, 4 of 20 did not arrive.)
    if memory.arrived or blocked:
        memory.stall = 0.0
    elif memory.in_conflict:
        memory.stall_out = 0.0
        if memory.stall == 0.0 or dist_g < memory.stall_best - _JAM_PROGRESS:
            memory.stall_best = dist_g
            memory.stall = memory.period if memory.stall == 0.0 else 0.0
        else:
            memory.stall += memory.period
    elif memory.stall > 0.0:
        memory.stall_out += memory.period
        if memory.stall_out > _JAM_GRACE or dist_g < memory.stall_best - _JAM_PROGRESS:
            memory.stall = 0.0
        else:
            memory.stall += memory.period
    u_eps = memory.u_eps if memory.u_eps is not None else u_c
    if memory.returning and u_eps < u_c and not true_b:
        # Pushed off its goal, it re-enters the conflict just past the arrival latch's
        # 2 goal_radius, and the u_iε held from there (k_u tanh(0.05) = 0.025 m/s) kept it
        # crawling for the rest of the conflict however far it was pushed: bench.scan
        # tight 9633, a13 1.2 m from its goal at 0.025 m/s for 200 s. Returning, the held
        # value is not below u_c (docs/protocol.md §12.1). Not with a class-B in view:
        # in crowd-many-b 9676 a01, returning at u_c instead of 0.021 m/s among circling
        # class-B, ran into a pincer of three of them (0.68 m; 0.87 m held). A silent
        # class-A is none here (lossy links, dead robots: the floor helped there too).
        u_eps = u_c

    # --- stepping aside (our addition): make way for a jammed class-A neighbour
    # within d_c. A field (19) cannot pass between two bodies nearer than about
    # 2 d_c, and parked agents do not move, so an agent whose way runs between
    # parked ones circles in front of them for ever (dense random crossings: 20
    # agents in a 10 m square, goals 1.3 m apart, 94 % arrived; 30 agents in 12 m,
    # goals 1.6 m apart, 0 of 8 runs with everyone arriving). Who steps aside: a
    # parked agent, or one within _YIELD_NEAR of its goal; and of two jammed agents
    # the one with the larger id once its jam has lasted _YIELD_JAMMED × jam_time
    # (a total order, so a knot of jammed agents cannot all wait for each other).
    # Stepping aside, the agent drives away from its neighbours (the field without
    # its goal term; after _ASIDE_OFF, off the line of travel of a jammed one it stands
    # ahead of: _out_of_the_way) at yield_speed under the same speed law, and _YIELD_HOLD
    # after the last jammed neighbour left d_c it drives back to its goal (or at once,
    # for _PIN_REST, when stepping aside does not move it: pinned). Never with a
    # class-B within R_c: that crowd has no room to spare. (A class-A that fell silent
    # does not count, as for the swirl: a dead robot does not move, and in dense
    # crossings with a kill the others arrived more often.)
    #
    # A parked agent also makes way for a class-A neighbour within d_c that is busy
    # with a class-B (its b flag) and closing in: fleeing a pincer, such a neighbour
    # needs the room, and (24) moves the parked one only once the gap is nearly d_m
    # (random 24 A + 6 B crowd 168: a16, between two converging class-B, backed
    # towards a parked a02 that stood still, and b04 hit it). Only where the parked
    # agent has no class-B in view at all, a silent class-A included: its own b is
    # then false. (Gated on true class-B only, two parked agents beside a dead robot,
    # both saying b, made way for each other in turn, for good.) Nor for a neighbour
    # whose b comes from silent class-A alone (its b_silent): nothing converges on it.
    # On a bursty channel two parked neighbours, each missing the other's messages,
    # took each other for silent, said b and made way in turn (bench.scan ring 7013,
    # 0.3 s / 50 % + bursts: 20 of 30 home, 25 with this).
    yielding = False
    parked = memory.arrived or dist_g < _YIELD_NEAR or blocked
    resting = memory.aside_rest > 0.0
    if resting:
        memory.aside_rest -= memory.period
    if not true_b and params.yield_speed > 0.0 and (
            (busy_near and parked and not n_b)
            or (jam_near and not resting
                and (memory.yield_t > 0.0 or parked
                     or (memory.stall >= _YIELD_JAMMED * params.jam_time
                         and jam_first < memory.owner)))):
        memory.yield_t = _YIELD_HOLD
        yielding = True
    elif memory.yield_t > 0.0:
        memory.yield_t -= memory.period
        yielding = memory.yield_t > 0.0
    if yielding:
        # Pinned: stepping aside for _PIN_TIME has not moved it _PIN_MOVE. It cannot
        # make way, and stepping aside keeps it off its goal and from homing: give it up
        # for _PIN_REST (bench.scan tight 9633: a21, 0.22 m from its goal, stepped aside
        # for a jammed a17 0.82 m off for 130 s at u = 0, pressed between a17 and two
        # parked agents, and a17 stood jammed too; given up, a21 went home and a17 by).
        if memory.aside == 0.0 or memory.aside_pin is None:
            memory.aside_pin = (x, y, 0.0)
        px_, py_, pt_ = memory.aside_pin
        if memory.aside + memory.period - pt_ >= _PIN_TIME:
            if (x - px_) ** 2 + (y - py_) ** 2 < _PIN_MOVE * _PIN_MOVE:
                yielding = False
                memory.yield_t = 0.0
                memory.aside_rest = _PIN_REST
            else:
                memory.aside_pin = (x, y, memory.aside + memory.period)
    memory.aside = memory.aside + memory.period if yielding else 0.0
    if yielding:
        # not jammed itself: stepping aside must not ask others to step aside
        memory.jam = 0.0
        memory.jammed = False
        memory.stall = 0.0
        memory.n_yield += 1

    # --- detour (ours): a knot among obstacles that the rules above do not untie. In a
    # pocket between obstacles, agents stepping aside are pressed against an obstacle
    # (the slide leaves them nothing to drive along) and the jammed ones wait for
    # them: 8 agents crossing 4 obstacles, fields 23 and 55 had 3 agents each stuck
    # for the last 150 s of 200. Stuck for _DETOUR_STALL (Memory.stuck: no nearer
    # than ever before; the stall clock restarts with each stepping aside, and knots of
    # agents taking turns to step aside never reached it), an agent steers to a
    # waypoint _DETOUR_LEN ϱ off to the right of its goal's bearing (the next try
    # turns further and reaches farther), clear of the obstacles, for at most
    # _DETOUR_TIME. Everything else (speed law, caps, slide) is as before: only the goal
    # the field (19) and the plan (17) steer to changes, and with it the configuration.
    # Only among obstacles, and never with a class-B in view (no time to spare) or while
    # stepping aside. Measured (docs/protocol.md §8): 757 → 768 of 768 agents arrived
    # (obstacle crossings 0-95, 200 s), 494 → 512 of 512 at 0.2 s / 30 % loss.
    if obstacles:
        _stuck_clock(memory, dist_g, parked, True)
    if memory.detour is not None:
        goal, obstacles = _detour_step(x, y, dist_g, goal, obstacles, memory, params,
                                       yielding or true_b or parked)
    elif obstacles and memory.stuck >= _DETOUR_STALL and not (yielding or true_b or parked):
        reach = _DETOUR_LEN * params.rho * (1.0 + _DETOUR_GROW * min(memory.detours, 4))
        wp = _detour_point(x, y, goal, obstacles, reach, memory.detours)
        memory.detours += 1
        if wp is None:  # no clear waypoint: try again after as long again
            memory.stuck = 0.0
            memory.stuck_best = dist_g
        else:
            memory.detour = wp
            memory.detour_t = _DETOUR_TIME
            memory.n_detour += 1
            goal = wp
            obstacles = _for_goal(obstacles, wp)

    if b_flag:
        case = _D if mu else _B
    elif mu:
        case = _C
    else:
        case = _A
    # Parked at the goal, the nominal speed is 0 even within a conflict; only
    # a neighbour's bound can move the agent then.
    if yielding:
        # (making way for a busy neighbour still ahead: turn first, standing, rather
        # than close on it while the heading comes round; and not on through the hold
        # once a class-B is in view)
        nominal = (params.yield_speed
                   if jam_near or (busy_near and not busy_ahead and not n_b) else 0.0)
    elif blocked and not true_b:
        # Our goal lies nearer than d_m (+ margin, − goal_radius) to a body that stands
        # and does not answer (a dead or paused robot, by its silence): the speed law
        # will never let us reach it. Wait where we are, as if parked, instead of
        # circling it: measured on a four-way crossing with a kill (bench.scan
        # four-way-kill 2), an agent whose goal was 0.71 m from the dead robot drove
        # 4-5 m every 20 s round it for 140 s. The speed law's bounds still move us;
        # once the body moves or talks again, the goal is ours again. (Not with a
        # class-B in view: fleeing one, from a pincer say, the speed must follow the
        # escape, not stand.)
        nominal = 0.0
        memory.n_blocked += 1
    else:
        nominal = 0.0 if memory.arrived else (u_eps if memory.in_conflict else u_c)
    nc = case == _B  # (23b): i attends to class-B only, its class-A neighbours must yield
    # A pincer (the escape below): two or more class-B closing in, or one closing on an
    # agent jammed among class-A, the jam being the other jaw (_JAM_JAW). (Boxed by three
    # jammed class-A 0.9-1.1 m off while one class-B closed at 0.33 m/s, the guard and
    # the plane choice had no way out: bench.scan circle-b 9727, 0.2 s / 30 %. One
    # class-B on any squeezed agent tipped five clean runs of 1101; docs/reliability.md
    # §2.)
    pincer = n_closing_b >= 2 or (n_closing_b == 1 and _JAM_JAW
                                  and memory.jam >= params.jam_time)
    if ups or los:
        if low > high:
            # Squeezed: no u meets every bound. Take the best compromise
            # (_max_min), and tell class-A neighbours whose bound is not met
            # that i is not cooperating with them.
            low = high = _max_min_search(ups, los, -u_max, u_max)
            memory.n_dropped += 1
            if low > a_high + 1e-9 or low < a_low - 1e-9:
                nc = True
            if pincer and b_bound:
                memory.escape = True  # kept while the pincer lasts (below)
        u = nominal
        if u < low:
            u = low
        elif u > high:
            u = high
        if case == _A and u < 0.0:
            u = 0.0  # (23a): never reverse, to avoid back-to-back collisions
    else:
        u = nominal
        case = _CONFLICT if memory.in_conflict else _FREE
    if u > u_max or u < -u_max:
        u = u_max if u > 0 else -u_max
        memory.n_sat_u += 1
    u_free = u
    if obstacles:
        u = _obstacle_cap(x, y, ct, st, u, obstacles, memory.period)

    if tracks and len(tracks) > n_b:
        _age_tracks(memory, neighbours, robust.escape_horizon)  # some are out of view
    # --- field (19) with the obstacles' plan (17) as attractive term; φ̇ ------
    esc = None
    back = False  # escaping backwards
    plan = None  # the planned escape's speed (m/s), when it plans
    if memory.escape:
        # Squeezed by two or more class-B closing in (a pincer: every heading the field
        # offers closes on one of them, the bounds cancel and the agent stalls
        # where their paths cross). Steer out, forwards or backwards, whichever needs
        # less turning: by default along the way out planned over escape_horizon
        # (_escape_plan: its direction and its speed); with escape_horizon = 0 or among
        # obstacles, along the heading that opens the distance to every threat fastest
        # (_escape_heading), at the speed law's speed. (Escaping, the field is not
        # needed: it is only computed when not escaping.)
        planning = robust.escape_horizon > 0.0 and not obstacles
        going = pincer
        seen_b = geo
        if planning and (going or (n_closing_b == 1 and memory.plan is not None)):
            seen_b = _with_tracks(geo, neighbours, memory, x, y, params.R_c)
            if not going:
                # Planning, and one class-B still closes: go on while the way straight
                # to the goal is predicted to close on someone. Ending when the second
                # stopped closing turned agents back into the pincer (bench.scan
                # crowd-many-b 15, bad channel: three class-B within 1 m, two of them
                # crossing; the guard then held a09 all but still until they hit).
                going = _way_closes(seen_b, x, y, theta, goal, u_max, params.omega_max,
                                    d_m + margin, robust.escape_horizon)
        if not going:
            esc = None
        elif planning:
            gx = gy = 0.0  # the way to the goal (not to memory.aim: the same point)
            if dist_g > 0.0:
                gx, gy = -dgx / dist_g, -dgy / dist_g
            esc, plan = _escape_search(seen_b, theta, u_max, params.omega_max, d_m + margin,
                                       robust.escape_horizon, memory.plan, gx, gy)
            memory.plan = (esc, plan)
        else:
            esc = _escape_heading(geo, d_c, d_eps, u_max)
        if esc is None:
            memory.escape = False
            memory.plan = None
    if esc is None:
        # Homing (ours): the blend (19) switches the goal term off within d_r of any
        # neighbour, so a goal nearer than d_r to a parked neighbour's could never be
        # reached (20 agents in 10 m, goals 0.9 m apart: 145 of 160 arrived). Near a
        # clear goal, steer by the goal term alone; the speed law (23)-(25) is
        # unchanged, and it is what keeps the distances (docs/protocol.md §8).
        # Pushed off after arriving (stepping aside for a jammed neighbour, say), home
        # from d_r: between neighbours parked 0.9 m from its goal the blend points away
        # from it, and the agent stood 0.35-0.7 m off, jammed, until one of them
        # stepped aside for it and was kept off in turn (bench.scan ring 9458).
        home = ((dist_g < (_home_radius(params) if obstacles else _HOME)
                 or (memory.returning and dist_g < params.d_r and not obstacles))
                and not yielding and not true_b and not memory.arrived)
        # ... and past a dead robot: a goal 0.8-1.1 m from a standing silent body was
        # orbited 1.1 m off that body for good (the goal term is off within d_r of it,
        # and homing's 0.3 m is never reached). Jammed within d_c of such a body that
        # stands within d_c of the goal, home until the goal is reached or no such
        # body is in view (below: round the body first where it stands in the way).
        # (Jammed by the stall clock too: circling at the edge of d_c, the jam clock
        # restarts each time the body leaves it.)
        if not dead_seen or memory.arrived or obstacles:
            memory.home_dead = False
        elif (dead_near and (memory.jam >= params.jam_time or memory.stall >= params.jam_time)
              and not yielding and not true_b):
            memory.home_dead = True
        home = home or (memory.home_dead and not yielding and not true_b)
        if home:
            # Clear: no neighbour within d_m + _HOME_CLEAR of the goal, but for a class-A
            # beyond d_m that stands there, heard and not jammed (parked at its own goal,
            # say); a silent body is still gone round (below). (With every neighbour
            # counted, two goals 0.80-0.85 m apart, which the validator accepts, were
            # never both reached: whichever agent was at its goal blocked the other's
            # homing, stepped aside for it once it jammed, and was then blocked in turn;
            # a 28-agent perturbed circle swap went on so for 400 s. Counting none
            # beyond d_m cost dense crossings time: 30 agents in 10 m, one of 24 runs
            # 135 -> 209 s. The speed law keeps d_m either way.)
            gx0, gy0 = goal.x, goal.y
            lim2 = (d_m + _HOME_CLEAR) ** 2
            dm2 = d_m * d_m
            dead_ok = memory.home_dead  # homing past it: the dead robot does not count
            for nb in neighbours:
                g2 = (nb[1] - gx0) ** 2 + (nb[2] - gy0) ** 2
                if (g2 < lim2 and not (dead_ok and nb[12] and -_STANDING < nb[4] < _STANDING)
                        and (g2 < dm2 or nb[13] or nb[12] or not -_STANDING < nb[4] < _STANDING)):
                    home = False
                    break
        way = None
        if home and memory.home_dead:
            gb = math.sqrt((goal.x - dead_x) ** 2 + (goal.y - dead_y) ** 2)
            if gb < d_m + _HOME_CLEAR:
                # A goal on the body's d_m ring: the goal term's curves reach it only
                # through the ring, where the speed law stops the agent (5 of 70
                # lone agents stood pressed 0.18-0.2 m short of goals 0.82 m off).
                # Go round it, closing in on the goal's own radius as the goal nears:
                # that ring passes through it, and the speed law crawls near d_m
                # (at the goal's radius all the way round: 60 s for 0.8 m).
                # Less of the tangent as the goal's bearing nears ours (lined up with
                # the goal, straight in: a full tangent chose its side by a hair, and
                # flipped for good; random-12A4B crowd 8, kill).
                hold = gb + _ROUND * (dist_g / _RING_IN if dist_g < _RING_IN else 1.0)
                way = _round_dead(x, y, goal.x, goal.y, dead_x, dead_y, hold, _RING_ALIGN)
            elif _in_the_way(x, y, goal.x, goal.y, dead_x, dead_y, d_m + _HOME_CLEAR):
                way = _round_dead(x, y, goal.x, goal.y, dead_x, dead_y, d_m + _ROUND)
        if way is not None:
            # Homing past a dead robot that stands in the straight way to the goal
            # (the field's local minimum: straight homing pressed us against it): round
            # it first.
            fx, fy = way
            phi = math.atan2(fy, fx)
            phi_dot = 0.0
        elif home:
            fx, fy, phi, phi_dot = field_and_rate(x, y, u * ct, u * st, goal, (), params)
        else:
            # Jammed among class-A only (no class-B sensed by us, none reported by a
            # neighbour: µ), the nodes swirl (Params.swirl). Measured on perturbed circle
            # swaps of 16-30 agents (36 runs, ideal and impaired channels): 90 % arrived
            # without, 100 % with, mean time to converge 108 s -> 73 s. Without the µ
            # gate it cost on paper-20-classB (docs/protocol.md §8). A neighbour whose b
            # comes from silent class-A alone (b_silent: a lossy channel, a dead robot)
            # does not hold it off: on dense circle swaps at 0.3 s / 50 % µ was on for
            # nearly everyone, and the swirl never ran.
            fx, fy, phi, phi_dot = field_and_rate(
                x, y, u * ct, u * st, goal, neighbours, params, obstacles, bump,
                (_out_of_the_way(geo, neighbours, d_c)
                 if yielding and jam_near and memory.aside >= _ASIDE_OFF else geo),
                0.0 if true_b or mu_b or memory.jam < params.jam_time else params.swirl,
                not yielding)
    else:
        back = math.cos(theta - esc) < 0.0
        if back:
            esc = wrap(esc + math.pi)
        if plan is not None:
            # The planned way out, as planned: turn first (u = 0 until the heading is
            # within _PLAN_ALIGN of it, within the law's bounds when they fit), then
            # the plan's speed, bounds or not. Squeezed, the law's compromise crawled
            # at 0.17 m/s ahead of two class-B into the point where their paths met
            # (bench.scan crowd-many-b 16). With the bounds met, they still drove an
            # agent along the way the plan had found closed: random 24 A + 6 B crowd
            # 242, a08 at 39.5 s, bounds of 0.68 m/s and up forward against a plan of
            # 1 m/s backwards; three class-B hit it 1 s later. (The plan scores every
            # class-B in view, and the tracked ones out of it, over 5 s; the guard
            # still has the last word.)
            sp = plan if abs(wrap(esc - theta)) < _PLAN_ALIGN else 0.0
            un = -sp if back else sp
            if sp == 0.0 and low < high:
                un = low if un < low else (high if un > high else un)
            u = un
        elif low < high and not obstacles:
            # The speed follows the escape: backwards when the escape is behind us. The
            # nominal speed is forwards, and with the bounds met it drove an agent
            # towards one of the class-B while its heading turned to back away from
            # both (perturbed paper-20-classB variant 24; 13 -> 11 of 288 variants).
            un = -nominal if back else nominal
            u = low if un < low else (high if un > high else un)
        phi = esc
        phi_dot = 0.0
        fx, fy = math.cos(esc), math.sin(esc)
        memory.n_escape += 1
    gamma = robust.plane_gamma
    # Latched for the encounter: switching the plane choice on and off with each lost
    # message did worse (per period: 15 of 288 delayed runs violating, latched: 9).
    if not n_b:
        memory.stale = False
    elif gamma > 0.0 and b_bound and not memory.stale:
        memory.stale = age_max >= robust.plane_age
    if (gamma > 0.0 and b_bound and memory.stale and not obstacles and plan is None
            and fx * fx + fy * fy > TINY):
        # The plane choice (Robust.plane_gamma): a heading and a speed chosen together.
        # The speed law (23) sets u along a heading the field chose without it;
        # squeezed between a class-B and a class-A, the two fight, and an agent
        # escaping a pincer crawled at the law's compromise (docs/reliability.md §3).
        # Take the velocity nearest the nominal one along the field or escape heading
        # that meets every bound as a half-plane; where none does, the class-B ones
        # alone. Steer to it; u is its component along the heading now, within the
        # law's bounds when they fit (when squeezed, the law's compromise stays).
        # Only once some neighbour's information is at least Robust.plane_age old: with
        # fresh information it changed nothing measurable (perturbed paper-20-classB,
        # 432 ideal-channel runs: 21 violating with it, 20 without) and it costs a
        # quarter of decide's time; on 0.2 s delay / 30 % loss, latched, it cut the
        # violating runs from 39 to 9 of 288 (5 with the reversing rules here).
        # The nominal velocity is along φ = atan2(F_y, F_x), or against it when
        # escaping backwards (9 -> 5 of 288 impaired variants). Not while the escape
        # plans: the plan already chose the velocity, over 5 s, and on the bad channel
        # this choice turned a planned way out into a wobble between the plan's heading
        # and its own, at 0.2-0.5 m/s, until three class-B hit (bench.scan
        # crowd-many-b 16, 0.3 s / 50 % with bursts, a09 at 56-60 s).
        k = (-nominal if back else nominal) / math.sqrt(fx * fx + fy * fy)
        v = _plane_velocity(k * fx, k * fy, geo, params, gamma)
        if v is not None:
            vx, vy = v
            sp = math.sqrt(vx * vx + vy * vy)
            if sp > 1e-6:
                uq = vx * ct + vy * st
                if uq < 0.0 and u < 0.0:
                    # Already backing away (the law or the escape reverses), and the
                    # velocity is behind: go on reversing into it. Turning round took
                    # 0.3 s at ω_max with u ≈ 0 between two class-B (variant 92);
                    # 11 -> 7 of 288 ideal variants, 9 -> 9 of 288 impaired. (Reversing
                    # whenever it is behind was worse: 23 of 288 impaired.)
                    vx = -vx
                    vy = -vy
                phi = math.atan2(vy, vx)
                phi_dot = 0.0
                fx, fy = vx / sp, vy / sp
                if low <= high:
                    u = low if uq < low else (high if uq > high else uq)
                memory.n_plane += 1
    if obstacles and esc is None:
        # Neighbours' repelling nodes (19) can point the field into an obstacle, where
        # the speed cap then holds the agent still: a ring of agents, each pressed
        # against an obstacle by the next, stalled for good (docs/protocol.md §16).
        fx, fy, phi, keep = _slide(x, y, fx, fy, phi, obstacles)
        phi_dot *= keep
    if u == 0.0 and ((blocked and not true_b) or (memory.arrived and not memory.in_conflict)):
        phi = theta  # parked at the goal (or waiting at a blocked one): keep the heading
        omega = 0.0
    elif fx * fx + fy * fy > TINY:
        fade = params.phi_dot_fade
        if fade > 0.0:
            # Where the blend (19) nearly cancels, its direction swings with every
            # centimetre; following φ̇ there made pairs spin in place (a livelock
            # measured in random crossings). Fade the feed-forward with ‖F*‖.
            nf = math.sqrt(fx * fx + fy * fy)
            if nf < fade:
                phi_dot *= nf / fade
        k_w = params.k_omega
        if b_near and params.k_omega_b > k_w:
            # A class-B will not wait for the heading: with the paper's gain it lags
            # the field by 1/k_ω = 0.4 s of the 1.3 s a class-B takes to cross the
            # band, and the speed law's leverage J = r_kiᵀη_i is the heading's.
            # Measured on paper-20-classB (144 perturbed ideal-channel variants +
            # 80 impaired runs): 22 + 14 violating at 2.5 for all, 5 + 12 at 4
            # near class-B (docs/reliability.md §4.2).
            k_w = params.k_omega_b
        omega = -k_w * wrap(theta - phi) + phi_dot
        if plan is not None:
            # The planned escape turns as it was planned: each way out is scored as a
            # turn in place at up to ω_max, then straight on (and the agent stands, above,
            # until it is within _PLAN_ALIGN). The heading law is an exponential approach
            # at k_ω_b = 4/s instead: an agent parked where three class-B paths meet at
            # 0.3 m/s (test_pincer.py) stood 0.2 s turning 41° to 20°, which ω_max does
            # in 0.04 s, while the way out closed; then the guard held it still and they
            # hit it (0.51 m). Turning so as to face the plan within one period
            # (saturated at ω_max below), it got out at 0.86 m. Doing so only while
            # standing, and steering by the law once driving, was measured worse
            # (docs/reliability.md §2).
            omega = -wrap(theta - phi) / memory.period
    else:
        # At the goal or where the blend cancels, the direction is undefined: hold.
        phi = theta
        omega = 0.0
    om = params.omega_max
    if omega > om or omega < -om:
        omega = om if omega > 0 else -om
        memory.n_sat_omega += 1
        # not with a class-B in view: one closing leaves no time to stand and turn (this
        # also keeps it out of the escape, which needs two)
        if not n_b:
            u, omega = _turn_first(theta, phi, phi_dot, u, omega, low if low > 0.0 else 0.0,
                                   om * _TURN_RADIUS * params.rho, k_w, om)
    if obstacles and omega:
        u = _end_heading_cap(x, y, theta, omega, memory.period, u, u_free, obstacles)
    horizon = robust.guard_horizon
    if b_near and horizon > 0.0 and not obstacles:
        # The guard (ours): the last word on the command while a class-B is near. Every
        # rule above steers by bounds on u along a heading that lags; squeezed between a
        # class-B and class-A, the compromise they reach can still close on someone
        # (docs/reliability.md §2, the guard). If holding the command is predicted to break d_m
        # within the horizon, take the (u, ω) of a small grid that keeps the most
        # clearance. Never without a class-B within d_c: class-A-only runs are exactly
        # the protocol's.
        seen = _unreversed_search(neighbours, geo, memory) if robust.guard_reversals else geo
        g = _guard_search(theta, u, omega, seen, params, margin, memory.period, horizon)
        if g is not None:
            u, omega = g
            memory.n_guard += 1
    elif memory.vel:
        memory.vel = {}
    # Jammed within _YIELD_NEAR of the goal on stale information, keep it to ourselves:
    # there parked neighbours step aside for it, and on lossy channels neighbours parked
    # on goals about 1.05 m apart pushed each other off in turn (docs/protocol.md §8).
    # On a perfect channel information is one period old and this never holds.
    say_jam = memory.jammed and (dist_g >= _YIELD_NEAR or age_max < robust.plane_age)
    return _tuple_new(Decision, (u, omega, b_flag, mu, nc, phi, case, len(neighbours) - n_b,
                                 n_b, d_min, say_jam, b_flag and not true_b))


# in agent radii ϱ: a turn at ω_max sweeping a circle this wide (5 cm for 0.4 m
# agents) is left alone (_turn_first)
_TURN_RADIUS = 0.125


def _in_the_way(x: float, y: float, gx: float, gy: float, bx: float, by: float,
                clear: float) -> bool:
    """Whether the straight way from (x, y) to the goal (gx, gy) passes nearer than
    ``clear`` (m) to a body at (bx, by). (A goal itself nearer than ``clear`` is on
    the body's ring: decide goes round the ring there and does not ask.)"""
    sx = gx - x
    sy = gy - y
    ss = sx * sx + sy * sy
    t = ((bx - x) * sx + (by - y) * sy) / ss if ss > TINY else 0.0
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    dx = x + sx * t - bx
    dy = y + sy * t - by
    return dx * dx + dy * dy < clear * clear


def _round_dead(x: float, y: float, gx: float, gy: float, bx: float, by: float,
                hold: float, align: float = 0.0) -> tuple[float, float] | None:
    """The unit direction round a body at (bx, by) on the goal's side: its tangent,
    turned in or out so as to hold ``hold`` (m) from it. With ``align`` (rad) > 0 the
    tangent is scaled by the angle from our bearing to the goal's round the body over
    ``align`` (at most 1), so that lined up with the goal only the turn in or out is
    left. None on top of the body, or where nothing is left (held and lined up)."""
    nx = x - bx
    ny = y - by
    r = math.sqrt(nx * nx + ny * ny)
    if r <= TINY:
        return None
    nx /= r
    ny /= r
    tx, ty = -ny, nx
    if align > 0.0:
        qx = gx - bx
        qy = gy - by
        w = math.atan2(nx * qy - ny * qx, nx * qx + ny * qy) / align
        w = 1.0 if w > 1.0 else (-1.0 if w < -1.0 else w)
        tx *= w
        ty *= w
    elif tx * (gx - x) + ty * (gy - y) < 0.0:
        tx = -tx
        ty = -ty
    k = _ROUND_GAIN * (r - hold)
    tx -= k * nx
    ty -= k * ny
    nt = math.sqrt(tx * tx + ty * ty)  # ≥ 1 without ``align``: t ⟂ n, both unit
    if nt <= TINY:
        return None
    return tx / nt, ty / nt


def _out_of_the_way(geo: list[tuple], neighbours: Sequence[Neighbour],
                    d_c: float) -> list[tuple]:
    """geo for the field of an agent that has stepped aside for _ASIDE_OFF: a jammed
    class-A neighbour within d_c that we stand ahead of repels us off its line of
    travel, not along it (its node moved to the foot of the perpendicular from us, at
    the same distance; on the line itself, to its left).

    Driven straight away from a jammed neighbour that was coming at it, a parked agent
    was pushed ahead of it all the way into that neighbour's own goal, between parked
    others, and neither got home: bench.scan swap 9608 (two blocks of 3 × 3 swapping,
    goals 1.41 m apart in rows, each approached along its row through the parked agent
    before it), 5 of 18 not home at 200 s in a 100 s cycle; off the line, 18 of 18.
    From the first period, though, it pushed parked agents on a ring of goals 0.9 m
    apart along the ring into each other's (ring 9458: 14 of 19, against 19): straight
    away is outwards there, and the jammed one passes within 5 s (docs/protocol.md §8)."""
    out = geo
    for k, item in enumerate(geo):
        nb = neighbours[k]
        if item[7] or not nb.jam or item[3] > d_c:
            continue
        rx, ry, d = item[0], item[1], item[2]
        c = math.cos(nb.theta)
        s = math.sin(nb.theta)
        along = rx * c + ry * s
        if along <= 0.0:
            continue  # behind it: away from it is out of its way
        px = rx - along * c
        py = ry - along * s
        n = math.sqrt(px * px + py * py)
        if n < 1e-3 * d:
            px, py, n = -s, c, 1.0  # on its line: to its left
        if out is geo:
            out = list(geo)
        out[k] = (px * d / n, py * d / n, *item[2:])
    return out


def _turn_first(theta: float, phi: float, phi_dot: float, u: float, omega: float,
                floor: float, wide: float, k_w: float, om: float) -> tuple[float, float]:
    """decide's (u, ω) once (26) asks for more than ω_max (ours; the paper's ω is not
    bounded): u scaled by cos⁺ of the heading error, but not below ``floor`` (the speed
    law's lower bound, or 0) nor below ``wide`` (ω_max · _TURN_RADIUS ϱ: a speed whose
    turn at ω_max sweeps no wider circle is left alone; with the default parameters
    that is 0.5 m/s, which the nominal speed k_u tanh(·) and yield_speed never exceed,
    so the rule never acts there), and ω by (26) again with φ̇ scaled alike, within
    ±ω_max. (The feed-forward of the agent's own motion is proportional to u; the part
    of φ̇ from the neighbours' motion is not, and scaling it too is an approximation.)
    u ≤ ``wide``, backing off included, is returned as it is.

    Why: at full speed a heading that cannot keep up with the field circles. With
    ω_max = 2 rad/s an agent skirting a parked neighbour's d_r circled 0.24 m loops at
    0.49 m/s for good, its heading 1-2.5 rad off the field (dense crossing 2; what the
    rule changes elsewhere: docs/protocol.md §13)."""
    if u <= wide:
        return u, omega
    e = wrap(theta - phi)
    c = math.cos(e)
    un = u * c if c > 0.0 else 0.0
    if un < floor:
        un = floor
    if un < wide:
        un = wide
    if un >= u:
        return u, omega
    w = -k_w * e + phi_dot * (un / u)
    return un, om if w > om else (-om if w < -om else w)


_DETOUR_STALL = 40.0  # s stuck (Memory.stuck) before a detour
_DETOUR_TIME = 10.0  # s, the longest a detour lasts
_DETOUR_LEN = 5.0  # how far the waypoint lies, in agent radii ϱ (2 m for 0.4 m agents)
# each further detour on the way to the goal reaches this share of _DETOUR_LEN farther,
# up to 3 × (a pocket of 12 agents between 4 obstacles: 379 of 384 arrived with 2 m
# every time, 384 with 2, 3, ... 6 m)
_DETOUR_GROW = 0.5
_DETOUR_REACH = 0.5  # this near the waypoint (in ϱ), the detour is over
# bearings of the waypoint relative to the goal's, in the order tried: right first, as
# every agent does, so that two facing each other pass; then left, then further back
_DETOUR_TURNS = tuple(a * math.pi for a in (-0.5, 0.5, -0.75, 0.75, 1.0, -0.25, 0.25))


def _stuck_clock(memory: Memory, dist_g: float, clear: bool, count: bool) -> None:
    """The detour's clock (Memory.stuck) one period on: cleared (with the count of
    detours) when ``clear``, restarted by 0.1 m of progress on the nearest so far, else
    counted on if ``count``."""
    if clear:
        memory.stuck = 0.0
        memory.stuck_best = dist_g
        memory.detours = 0
    elif dist_g < memory.stuck_best - _JAM_PROGRESS:
        memory.stuck_best = dist_g
        memory.stuck = 0.0
    elif count:
        memory.stuck += memory.period


def _detour_step(x: float, y: float, dist_g: float, goal: Goal,
                 obstacles: Sequence[ObstacleGeom], memory: Memory, params: Params,
                 stop: bool) -> tuple[Goal, Sequence[ObstacleGeom]]:
    """decide's running detour, one period on: the goal and obstacles to steer by. It
    ends on ``stop``, once _DETOUR_TIME is up, or within _DETOUR_REACH ϱ of the
    waypoint; then the stuck clock restarts, so the next detour needs as long again."""
    wp = memory.detour
    memory.detour_t -= memory.period
    if (stop or memory.detour_t <= 0.0
            or (x - wp.x) ** 2 + (y - wp.y) ** 2 < (_DETOUR_REACH * params.rho) ** 2):
        memory.detour = None
        memory.stuck = 0.0
        memory.stuck_best = dist_g
        return goal, obstacles
    memory.n_detour += 1
    return wp, _for_goal(obstacles, wp)


def _for_goal(obstacles: Sequence[ObstacleGeom], goal: Goal) -> list[ObstacleGeom]:
    """The obstacles as prepared for another goal: only the plan's axes depend on it."""
    out = []
    for ob in obstacles:
        px, py = obstacle_axis(ob.ox, ob.oy, goal.x, goal.y)
        out.append(replace(ob, px=px, py=py))
    return out


def _detour_point(x: float, y: float, goal: Goal, obstacles: Sequence[ObstacleGeom],
                  length: float, k: int) -> Goal | None:
    """decide's detour: the waypoint of the ``k``-th detour of an agent at (x, y), the
    first of _DETOUR_TURNS (starting with the k-th, so that each try turns another way)
    whose straight way there keeps out of every obstacle's ϱ_Z and which lies outside
    every blending zone, at ``length`` (m) or else half of it; None if there is none.
    Its heading is the direction of travel, so that the dipole (8) leads straight there."""
    psi = math.atan2(goal.y - y, goal.x - x)
    n = len(_DETOUR_TURNS)
    for reach in (length, 0.5 * length):
        for j in range(n):
            a = psi + _DETOUR_TURNS[(k + j) % n]
            ca = math.cos(a)
            sa = math.sin(a)
            wx = x + reach * ca
            wy = y + reach * sa
            for ob in obstacles:
                ex = ob.ox - x
                ey = ob.oy - y
                t = ex * ca + ey * sa  # nearest point of the way to the centre
                t = 0.0 if t < 0.0 else (reach if t > reach else t)
                if ((t * ca - ex) ** 2 + (t * sa - ey) ** 2 < ob.rho_z * ob.rho_z
                        or (wx - ob.ox) ** 2 + (wy - ob.oy) ** 2 < ob.rho_f2):
                    break
            else:
                return Goal.make(wx, wy, a)
    return None


_OVERSHOOT = 1.5  # m, an agent past its goal line nearer than this re-approaches straight
_LOOP = 2.0  # the dipole's loop back, as a multiple of the direct distance, worth avoiding
_JAM_PROGRESS = 0.1  # m nearer the goal that counts as progress (Params.jam_time)
_CAP_MARGIN = 0.001  # share of an obstacle's blend the speed cap stops short of ϱ_Z
# of the clearance left to ϱ_Z, the most an agent may close on an obstacle in one period
_CAP_PERIOD = 0.5
_PUSH_MIN = 0.02  # inside that margin the slid field points out by at least this (≈ 1°)
_JAM_GRACE = 2.0  # s out of every neighbour's d_c before a stall is forgotten
# m, within this of its goal, with the goal itself clear (no neighbour nearer to it than
# d_m + _HOME_CLEAR, but for a parked class-A beyond d_m) and no class-B within R_c, an
# agent steers by its goal term alone
_HOME = 0.3
_HOME_CLEAR = 0.05  # m
# A lone agent among obstacles this many radii ϱ from its goal that has not come
# _ORBIT_PROGRESS ϱ nearer in jam_time homes (decide); 1 m and 0.1 m at ϱ = 0.4 m.
_ORBIT_REACH = 2.5
_ORBIT_PROGRESS = 0.25
# s of stepping aside without a break after which a jammed neighbour's line of travel
# is left sideways, not along (_out_of_the_way): straight away first, since on a ring of
# goals sideways is where the parked neighbours stand
_ASIDE_OFF = 5.0
# stepping aside that has not moved the agent _PIN_MOVE (m) in _PIN_TIME (s) is given up
# for _PIN_REST (s), for jammed neighbours (decide)
_PIN_TIME = 10.0
_PIN_MOVE = 0.1
_PIN_REST = 10.0
_YIELD_HOLD = 1.0  # s, stepping aside lasts this long after its last reason (neighbour)
_YIELD_NEAR = 0.3  # m, this near its goal an agent steps aside as if it were parked
# m/s: a silent body sensed slower than this stands (a goal it covers is blocked: decide)
_STANDING = 0.01
# going round a dead robot (decide): this far beyond d_m (m), and how hard a metre off
# that circle turns the heading in or out (1/m)
_ROUND = 0.25
_RING_IN = 0.5  # m: a goal on a dead robot's ring is closed in on from this far from it
_RING_ALIGN = 0.5  # rad: ... and gone round at full tangent from this far round it
_ROUND_GAIN = 2.0
# Of two jammed agents the one with the larger id steps aside, once its own jam has
# lasted this many times jam_time: the swirl gets its chance first.
_YIELD_JAMMED = 2.0
_CLOSING = 0.02  # m/s, a class-B approaching faster than this can close a pincer
# a jam (jam_time in the conflict with no progress) is a pincer's second jaw: one class-B
# closing on a jammed agent is escaped as two are (decide, the pincer escape)
_JAM_JAW = True
_TWO_PI = 2.0 * math.pi
_GRID16 = tuple((_TWO_PI * k / 16, math.cos(_TWO_PI * k / 16), math.sin(_TWO_PI * k / 16))
                for k in range(16))


# the pincer escape's plan (_escape_plan): class-A are predicted over this long (s): they
# react; the clearance that counts as enough (m); the heading error (rad) from which it
# drives. 0.8 s, not 1 s: held to their velocity for 1 s, the class-A a pincer pressed an
# agent against ruled out every way out (the best planned clearance stayed 0.02-0.08 m
# below d_m), and the plan flipped between opposite ways until the class-B hit
# (bench.scan circle-b 9704, a12, 24.8-25.4 s), while the class-A backed off as (24)
# has them do. Runs touching, of 2614 with class-B (fresh scan seeds on three channels,
# the perturbed paper-20-classB and random crowds this escape was tuned on, the fault
# sweep): 10 -> 6, two of them new, and one agent herded off (never before). A change
# of course with fewer runs on the wrong side, not a cure: 0.75 s did as well but broke
# the fault sweep's kill run, 0.5 and 0.25 s broke more (docs/reliability.md §2, "the
# plan lets class-A react")
_PLAN_A_HORIZON = 0.8
_PLAN_ENOUGH = 0.3
_PLAN_ALIGN = 0.35
_GRID36 = tuple((_TWO_PI * k / 36, math.cos(_TWO_PI * k / 36), math.sin(_TWO_PI * k / 36))
                for k in range(36))


def _escape_plan(geo: Sequence[tuple], theta: float, u_max: float, omega_max: float,
                 d_m: float, horizon: float,
                 seed: tuple[float, float] | None = None,
                 gx: float = 0.0, gy: float = 0.0) -> tuple[float, float]:
    """The pincer escape's way out (Robust.escape_horizon): (direction of travel, rad;
    speed, m/s). Each of 36 directions × {½, 1} u_max is predicted as a turn in place at
    ω_max (forwards or backwards, whichever turns less) and then straight on, every
    neighbour at its known velocity: class-B over ``horizon``, class-A over
    _PLAN_A_HORIZON (0.8 s). The largest nearest approach minus d_m wins (capped at
    _PLAN_ENOUGH), then the faster, then one that does not turn its back on the goal
    (within 90° of ``gx, gy``, the unit vector to it; zeros at it), then the less
    turning, then the first.

    Why: the opening-rate heading (_escape_heading) looks at the rates now, and class-B
    whose paths converge keep closing on an agent that backs away ahead of them; each
    of the 5 pile-ups of 778 crowd runs traced (docs/reliability.md §2) had straight
    ways out at u_max that kept d_m from every class-B for 5 s until 1-1.8 s before the
    hit, while the agent backed off at the law's 0.17-0.5 m/s. ``d_m`` here includes
    Robust.margin. Why the goal before the turning: two class-B closing on parallel
    lines make a pincer too, and of the ways out that keep enough clearance from them,
    straight back ahead of them turns least; each time the agent turned for its goal
    behind them the plan backed it away again, and herded it 35 m off (bench.scan
    circle-b 9824, docs/reliability.md §2).

    The reference of protocol._fast.escape_plan (with _plan_threats and _plan_clear): a
    change here is a change there, or tests/unit/test_fast.py fails."""
    threats = _plan_threats(geo, u_max, d_m, horizon)
    best = (theta, 0.0)
    # A warm start: the last period's plan, when it is a candidate still, is scored
    # first. No candidate with less clearance than it can be the answer, so each is
    # dropped as soon as a neighbour holds it below that (exact: the same choice).
    bound = -math.inf
    seed_key = None
    if seed is not None:
        sa_, ssp = seed
        k = round(sa_ / _TWO_PI * 36) % 36
        if _GRID36[k][0] == sa_ and ssp in (u_max, 0.5 * u_max):
            e = abs(wrap(sa_ - theta))
            turn = (e if e < math.pi - e else math.pi - e) / omega_max
            bound = _plan_clear(threats, turn, ssp * _GRID36[k][1], ssp * _GRID36[k][2],
                                d_m, -math.inf)
            seed_key = (bound, ssp,
                        0.0 if _GRID36[k][1] * gx + _GRID36[k][2] * gy < 0.0 else 1.0, -turn)
    best_key = (-math.inf, 0.0, 0.0, 0.0)
    for a, ca, sa in _GRID36:
        e = abs(wrap(a - theta))
        turn = (e if e < math.pi - e else math.pi - e) / omega_max
        fwd = 0.0 if ca * gx + sa * gy < 0.0 else 1.0  # not turning its back on the goal
        for sp in (u_max, 0.5 * u_max):
            if best_key[0] >= _PLAN_ENOUGH and (sp < best_key[1] or (
                    sp == best_key[1] and (fwd < best_key[2] or (
                        fwd == best_key[2] and -turn <= best_key[3])))):
                continue  # cannot beat an enough clearance on speed, goal or turning
            if seed_key is not None and bound >= _PLAN_ENOUGH and (
                    sp < seed_key[1] or (sp == seed_key[1] and (fwd < seed_key[2] or (
                        fwd == seed_key[2] and -turn < seed_key[3])))):
                continue  # below the warm start's key: cannot be the answer
            stop = best_key[0] if best_key[0] > bound else bound
            least = _plan_clear(threats, turn, sp * ca, sp * sa, d_m, stop)
            key = (least, sp, fwd, -turn)
            if key > best_key:
                best_key = key
                best = (a, sp)
    return best


def _age_tracks(memory: Memory, neighbours: Sequence[Neighbour], keep: float) -> None:
    """Memory.tracks of class-B out of view (not among ``neighbours``): one control
    period older, forgotten after ``keep`` s. (decide writes those in view.)"""
    tracks = memory.tracks
    here = {nb[0] for nb in neighbours if nb[6]}
    period = memory.period
    for nid in [nid for nid in tracks if nid not in here]:
        bx, by, vx, vy, age = tracks[nid]
        age += period
        if age > keep:
            del tracks[nid]
        else:
            tracks[nid] = (bx, by, vx, vy, age)


def _with_tracks(geo: list[tuple], neighbours: Sequence[Neighbour], memory: Memory,
                 x: float, y: float, sense: float) -> list[tuple]:
    """``geo`` and, for each class-B of Memory.tracks out of view, where it is now if it
    kept its velocity (as geo items: class-B, nothing inflated); a track that puts it
    within ``sense`` (m, the sensing range R_c), where it would be in view, is dropped.

    Why: the plan looks 5 s (5 m at u_max) ahead, sensing only R_c (1.25 m in the
    paper's runs). A class-B just beyond it is where the plan would drive: random
    24 A + 6 B crowd 242, a08, 39.0-39.6 s, b04 went in and out of view at 1.25 m, and
    the plan flipped between 100° and 280° (towards b04) every period while b00 and b03
    closed; a08 stood still until they hit it."""
    here = {nb[0] for nb in neighbours}
    out = list(geo)
    sqrt = math.sqrt
    tracks = memory.tracks
    for nid, (bx, by, vx, vy, age) in list(tracks.items()):
        if nid in here:
            continue
        rx = x - (bx + vx * age)
        ry = y - (by + vy * age)
        d = sqrt(rx * rx + ry * ry)
        if d < sense:
            del tracks[nid]  # it would be in view there: it turned or stopped elsewhere
            continue
        out.append((rx, ry, d, d, vx, vy, True, True, 0.0))
    return out


def _plan_threats(geo: Sequence[tuple], u_max: float, d_m: float,
                  horizon: float) -> list[tuple]:
    """The neighbours of ``geo`` that can limit a move of _escape_plan's, nearest first,
    as _plan_clear takes them."""
    # A neighbour that no move at up to u_max can bring within d_m + _PLAN_ENOUGH over
    # its horizon (1 µm to spare for rounding) only ever gives the cap, so it is left
    # out; the rest nearest first, so that a candidate that cannot win is dropped after
    # fewer of them. Neither changes a clearance below the cap.
    sqrt = math.sqrt
    lim = d_m + _PLAN_ENOUGH + 1e-6
    threats = []
    for rx, ry, d, _de, kvx, kvy, _heavy, is_b, _s in geo:
        t_end = horizon if is_b else _PLAN_A_HORIZON
        ww = kvx * kvx + kvy * kvy
        if d - (u_max + sqrt(ww)) * t_end >= lim:
            continue
        threats.append((d, rx, ry, kvx, kvy, ww, t_end))
    threats.sort()
    return threats


def _way_closes(geo: Sequence[tuple], x: float, y: float, theta: float, goal: Goal,
                u_max: float, omega_max: float, d_m: float, horizon: float) -> bool:
    """Whether turning to the goal and driving straight at it at u_max comes within
    ``d_m`` of a neighbour of ``geo``, scored as _escape_plan scores its moves."""
    a = math.atan2(goal.y - y, goal.x - x)
    e = abs(wrap(a - theta))
    turn = (e if e < math.pi - e else math.pi - e) / omega_max
    return _plan_clearance(geo, turn, u_max * math.cos(a), u_max * math.sin(a), u_max, d_m,
                           horizon) < 0.0


def _plan_clearance_py(geo: Sequence[tuple], turn: float, vx: float, vy: float, u_max: float,
                       d_m: float, horizon: float) -> float:
    """_plan_clear of one move against ``geo``'s threats, no stop (what _way_closes
    scores; protocol._fast.plan_clearance is its compiled twin)."""
    return _plan_clear(_plan_threats(geo, u_max, d_m, horizon), turn, vx, vy, d_m, 0.0)


def _plan_clear(threats: Sequence[tuple], turn: float, vx: float, vy: float, d_m: float,
                stop: float) -> float:
    """_escape_plan's clearance of one candidate: the least nearest approach minus d_m
    over ``threats`` (capped at _PLAN_ENOUGH) of a turn in place for ``turn`` s and then
    straight on at (vx, vy); returns as soon as it is below ``stop``, and then moves the
    threat that showed it to the front of ``threats``."""
    least = _PLAN_ENOUGH
    for j, (_d, rx, ry, kvx, kvy, ww, t_end) in enumerate(threats):
        # r = r_i − r_k: over the turn i stands (r moves at −v_k), then r moves at v − v_k.
        # The nearest approach on each leg is written out as in _clearance (a helper per
        # leg cost the guard 9 %); _clearance itself does not fit: one horizon for all,
        # its own cap, and a first leg that moves.
        t1 = turn if turn < t_end else t_end
        t = 0.0
        if ww > 1e-12:
            t = (rx * kvx + ry * kvy) / ww
            t = 0.0 if t < 0.0 else (t1 if t > t1 else t)
        ax = rx - kvx * t
        ay = ry - kvy * t
        m = ax * ax + ay * ay
        if t_end > t1:
            bx = rx - kvx * t1
            by = ry - kvy * t1
            wx = vx - kvx
            wy = vy - kvy
            w2 = wx * wx + wy * wy
            t = 0.0
            if w2 > 1e-12:
                t = -(bx * wx + by * wy) / w2
                rest = t_end - t1
                t = 0.0 if t < 0.0 else (rest if t > rest else t)
            ax = bx + wx * t
            ay = by + wy * t
            m2 = ax * ax + ay * ay
            if m2 < m:
                m = m2
        c = math.sqrt(m) - d_m
        if c < least:
            least = c
            if least < stop:
                if j:  # the next candidate is tried against this threat first
                    threats.insert(0, threats.pop(j))
                break  # cannot win any more
    return least


def _escape_heading(geo: Sequence[tuple], d_c: float, d_eps: float,
                    u_max: float) -> float | None:
    """The direction of travel that maximises the smallest weighted opening rate
    d|r_ki|/dt over the threats (class-B within d_c, class-A within d_ε), i
    moving at u_max and each threat keeping its velocity; weights grow as a
    threat nears. None unless two or more class-B that near are closing in: a
    single class-B is the paper's case, and escaping it was measured to cost
    more in the dense paper-20-classB crowd than it saved."""
    threats = []
    n_closing = 0
    for rx, ry, d, de, kvx, kvy, _heavy, is_b, _s in geo:
        if d <= TINY or de > (d_c if is_b else d_eps):
            continue
        ex, ey = rx / d, ry / d
        closing = ex * kvx + ey * kvy
        # A standing class-B (a dead robot) cannot close a pincer: the field goes round it.
        n_closing += is_b and closing > _CLOSING
        threats.append((1.0 / (max(de, 0.0) + 0.05), ex, ey, closing))
    if n_closing < 2:
        return None  # one class-B alone is the paper's case: (25) and the field handle it

    # Nearest (heaviest) first: their slack is the likeliest minimum, so a direction
    # that cannot win is dropped after fewer terms. (The min does not depend on order.)
    threats.sort(reverse=True)
    # Coarse to fine: 16 directions, then three refinements around the best
    # (to 2.8°, finer than the steering can follow within a period). The coarse
    # directions' cosines are tabled (_GRID16: the same floats math.cos gives).
    best_a = 0.0
    best = -math.inf
    for a, ca, sa in _GRID16:
        cx = u_max * ca
        cy = u_max * sa
        m = math.inf
        for w, ex, ey, closing in threats:
            r = w * (ex * cx + ey * cy - closing)
            if r < m:
                m = r
                if m <= best:
                    break  # cannot beat the best any more: the rest cannot raise a min
        if m > best:
            best, best_a = m, a
    step = _TWO_PI / 32
    for _ in range(3):
        for a in (best_a - step, best_a + step):
            cx = u_max * math.cos(a)
            cy = u_max * math.sin(a)
            m = math.inf
            for w, ex, ey, closing in threats:
                r = w * (ex * cx + ey * cy - closing)
                if r < m:
                    m = r
                    if m <= best:
                        break
            if m > best:
                best, best_a = m, a
        step *= 0.5
    return wrap(best_a)


def _plane_velocity(vdx: float, vdy: float, geo: Sequence[tuple], params: Params,
                    gamma: float) -> tuple[float, float] | None:
    """The velocity v nearest (vdx, vdy) (m/s) with |v| ≤ u_max that meets, for each
    neighbour, n·v ≥ b, n the unit vector from it to us and d̃ its shrunk distance:
    a class-B within d_c, b = u_o − γ (d̃ − d_m) (a barrier: some opening rate is
    asked for already at d_c); a class-A within d_ε, b = (1 − w) s (n·v_k) − w u_max,
    the bound (24) as a half-plane, with its blend weight w and share s. Where no
    velocity meets them all, the nearest that meets the class-B ones; None if none
    does. ``geo`` is decide's per-neighbour tuple. (With Params.hysteresis, a class-A
    still counts only within d_ε here, not within the speed law's wider band.)"""
    d_m = params.d_m
    d_c = params.d_c
    d_eps = params.d_r - params.epsilon
    u_max = params.u_max
    w_a = d_eps - d_m
    cons_b = []
    cons_a = []
    for rx, ry, d, de, kvx, kvy, _heavy, is_b, s in geo:
        if d < TINY:
            continue
        if is_b:
            if de <= d_c:
                cons_b.append((rx / d, ry / d, s - gamma * (de - d_m)))
        elif de <= d_eps:
            w = (de - d_m) / w_a
            if w < 0.0:
                w = 0.0
            cons_a.append((rx / d, ry / d, (1.0 - w) * s * (rx * kvx + ry * kvy) / d - w * u_max))
    if not cons_a:
        return _nearest_velocity(vdx, vdy, cons_b, u_max)
    # class-B first (their lines are the likeliest to hold the optimum)
    v = _nearest_velocity(vdx, vdy, cons_b + cons_a, u_max)
    if v is None:
        v = _nearest_velocity(vdx, vdy, cons_b, u_max)
    return v


def _nearest_velocity(vdx: float, vdy: float, cons: Sequence[tuple[float, float, float]],
                      u_max: float) -> tuple[float, float] | None:
    """The point of the disc |v| ≤ u_max nearest (vdx, vdy) with n·v ≥ b for every
    (n_x, n_y, b) of ``cons`` (n unit vectors); None if there is none.

    Incremental (RVO2's linearProgram2): the optimum for the first k half-planes
    that violates the next lies on that half-plane's line, a 1-D problem."""
    r2 = u_max * u_max
    vx, vy = vdx, vdy
    n2 = vx * vx + vy * vy
    if n2 > r2:
        k = u_max / math.sqrt(n2)
        vx *= k
        vy *= k
    for i, (nx, ny, b) in enumerate(cons):
        if nx * vx + ny * vy >= b - 1e-9:
            continue
        # On this half-plane's line v = b n + t τ: within the disc, and the earlier ones.
        h2 = r2 - b * b
        if h2 < 0.0:
            return None
        h = math.sqrt(h2)
        tl = -h
        tr = h
        px = b * nx
        py = b * ny
        for k in range(i):
            mx, my, bj = cons[k]
            den = my * nx - mx * ny  # m·τ, τ = (−n_y, n_x)
            num = bj - (mx * px + my * py)
            if -1e-12 < den < 1e-12:
                if num > 1e-9:
                    return None  # parallel, and this line lies outside it
                continue
            t = num / den
            if den > 0.0:
                if t > tl:
                    tl = t
            elif t < tr:
                tr = t
            if tl > tr:
                return None
        t = nx * vdy - ny * vdx
        t = tl if t < tl else (tr if t > tr else t)
        vx = px - t * ny
        vy = py + t * nx
    return vx, vy


_GUARD_OK = 0.02  # m of predicted clearance beyond d_m that leaves the command alone
_GUARD_ENOUGH = 0.05  # m, clearances beyond this tie: the grid command nearest wins


def _guard(theta: float, u: float, omega: float, geo: Sequence[tuple], params: Params,
           margin: float, period: float, horizon: float) -> tuple[float, float] | None:
    """decide's guard: None if holding (u, ω) keeps every neighbour at least
    d_m + margin + _GUARD_OK away over ``horizon`` (s), as _clearance predicts it;
    otherwise the (u, ω) of the grid {−1, −½, 0, ½, 1} × (u_max, ω_max), plus the
    command's own u and ω, with the largest clearance (capped at _GUARD_ENOUGH),
    the nearest to the command among equals (the first in grid order among equally
    near); None if none does better than the command.

    Every neighbour counts, class-A ones too: squeezed by a class-B, the bounds let
    pairs of class-A close on each other as well (perturbed paper-20-classB, ideal
    channel: 4 of the 7 violating runs had an A-A pair). The prediction uses what decide
    knows, without the shrink for the age of the information: with it, on 0.2 s
    delay every class-A neighbour looked nearer than d_m and the guard fought the
    speed law (47 of 288 runs violating, against 5 without the guard).

    The reference of protocol._fast.guard (with _clearance): a change here is a change
    there, or tests/unit/test_fast.py fails."""
    floor = params.d_m + margin
    step = period if period < horizon else horizon
    rest = horizon - step
    cos = math.cos
    sin = math.sin
    h = theta + 0.5 * omega * step
    g = theta + omega * step
    # (with no stop it never breaks, so it leaves geo's order alone)
    c0 = _clearance(u * cos(h), u * sin(h), u * cos(g), u * sin(g), geo, floor, step, rest,
                    -math.inf)
    if c0 >= _GUARD_OK:
        return None
    um = params.u_max
    om = params.omega_max
    us = (-um, -0.5 * um, 0.0, 0.5 * um, um, u)
    ws = (-om, -0.5 * om, 0.0, 0.5 * om, om, omega)
    turns = []  # per ω: the chord's direction over the first step, the heading after it
    for wc in ws:
        h = theta + 0.5 * wc * step
        g = theta + wc * step
        turns.append((cos(h), sin(h), cos(g), sin(g)))
    # Nearest the command first; equal costs in grid order. Then a candidate only wins
    # with strictly more clearance, so each stops as soon as one neighbour holds it to
    # the best so far, and the search once one has enough. Nearest neighbours first:
    # they are the likeliest to stop it.
    # A candidate that moves exactly as an earlier one in that order cannot win, so it
    # is not tried: the command's own u (ω) when it equals a grid value (saturated
    # commands often do), and every u = 0 but the first (standing still, the turn
    # changes nothing over the horizon). Same choice, up to 15 of 36 fewer predictions.
    ks = range(6) if omega not in ws[:5] else range(5)
    rows = range(6) if u not in us[:5] else range(5)
    cands = [(abs(us[n] - u) / um + abs(ws[k] - omega) / om, 6 * n + k)
             for n in rows if n != 2 for k in ks]
    # standing still: the first of them in order (the same float costs, so the same tie
    # breaks: an ω term below half an ulp of the u term does not count)
    cands.append(min((abs(0.0 - u) / um + abs(ws[k] - omega) / om, 12 + k) for k in ks))
    cands.sort()
    near = sorted(geo, key=_third)
    best_c = c0
    best = None
    for _cost, idx in cands:
        uc = us[idx // 6]
        c1, s1, c2, s2 = turns[idx % 6]
        c = _clearance(uc * c1, uc * s1, uc * c2, uc * s2, near, floor, step, rest, best_c)
        if c > best_c:
            best_c = c
            best = (uc, ws[idx % 6])
            if c >= _GUARD_ENOUGH:
                break
    return best


def _unreversed(neighbours: Sequence[Neighbour], geo: list[tuple],
                memory: Memory) -> list[tuple]:
    """``geo`` as the guard predicts it: a class-A neighbour whose velocity points
    against the one it had in the last period (memory.vel) at the mean of the two.
    Records this period's velocities.

    Why: two class-A facing each other, both guarded, fell into an antiphase. Each period
    one predicts the other at its last velocity, one period old: after a period in
    which both reversed, advancing looks safe to both, so both advance; then both
    reverse again. They went nowhere while a class-B closed on each (fresh variant
    336 of perturbed paper-20-classB, ideal channel). The mean of a reversal is about
    standing still, which is what such a neighbour does on average."""
    prev = memory.vel
    vel = {}
    out = geo
    for k, item in enumerate(geo):
        if item[7]:
            continue  # class-B (or silent class-A): its sensed motion, as it is
        nid = neighbours[k][0]
        vel[nid] = item  # (its geo item: no tuple of its own to build)
        pv = prev.get(nid)
        if pv is not None:
            kvx = item[4]
            kvy = item[5]
            px = pv[4]
            py = pv[5]
            if kvx * px + kvy * py < 0.0:
                if out is geo:
                    out = list(geo)
                out[k] = (item[0], item[1], item[2], item[3], 0.5 * (kvx + px),
                          0.5 * (kvy + py), item[6], item[7], item[8])
    memory.vel = vel
    return out


def _third(item: tuple) -> float:
    return item[2]


def _clearance(v1x: float, v1y: float, v2x: float, v2y: float, geo: Sequence[tuple],
               floor: float, step: float, rest: float, stop: float) -> float:
    """The smallest distance minus ``floor`` (m) to any neighbour of ``geo`` while we
    move at v1 for ``step`` s (the chord of the arc a held ω draws) and then at v2 for
    ``rest`` s, every neighbour at its known velocity; capped at _GUARD_ENOUGH.
    Returns as soon as it is known to be ``stop`` or less, and then moves the neighbour
    that showed it to the front of ``geo`` (the next candidate's likeliest stopper)."""
    sqrt = math.sqrt
    least = _GUARD_ENOUGH
    for j, (rx, ry, _d, _de, kvx, kvy, _heavy, _is_b, _s) in enumerate(geo):
        # r = r_i − r_k moves at w = v_i − v_k: nearest on each leg where r·w = 0. (The
        # two legs are written out: a helper per leg made the guard 9 % slower.)
        wx = v1x - kvx
        wy = v1y - kvy
        ww = wx * wx + wy * wy
        t = 0.0
        if ww > 1e-12:
            t = -(rx * wx + ry * wy) / ww
            t = 0.0 if t < 0.0 else (step if t > step else t)
        ax = rx + wx * t
        ay = ry + wy * t
        m = ax * ax + ay * ay
        bx = rx + wx * step
        by = ry + wy * step
        wx = v2x - kvx
        wy = v2y - kvy
        ww = wx * wx + wy * wy
        t = 0.0
        if ww > 1e-12:
            t = -(bx * wx + by * wy) / ww
            t = 0.0 if t < 0.0 else (rest if t > rest else t)
        ax = bx + wx * t
        ay = by + wy * t
        m2 = ax * ax + ay * ay
        c = sqrt(m2 if m2 < m else m) - floor
        if c < least:
            least = c
            if c <= stop:
                if j:
                    geo.insert(0, geo.pop(j))
                break
    return least


def _home_radius(params: Params) -> float:
    """Homing's reach among obstacles: _HOME, or 3/4 of the agent's radius where that
    is less (paper-static's agents are 2 cm: its whole final approach is within 0.3 m,
    and there the plan (17) keeps the obstacles)."""
    r = 0.75 * params.rho
    return r if r < _HOME else _HOME


def _slide(x: float, y: float, fx: float, fy: float, phi: float,
           obstacles: Sequence[ObstacleGeom]) -> tuple[float, float, float, float]:
    """Inside an obstacle's blending zone, take away the share (1 − w) of the field's
    component pointing into it (all of it at ϱ_Z): slide along, do not press in.
    Returns (F_x, F_y, φ, the share of φ̇ to keep): the unslid field's φ̇ turns with
    its inward part, so it is scaled by the smallest w of the obstacles that slid
    it. (Kept whole, it held the heading a hair inside the tangent on ϱ_Z, where
    the speed cap let the agent creep at a few µm/s for good; without it the heading
    lags the tangent outwards.)"""
    near = []
    for ob in obstacles:
        rx = x - ob.ox
        ry = y - ob.oy
        d2 = rx * rx + ry * ry
        if d2 >= ob.rho_f2 or d2 <= TINY:
            continue
        d = math.sqrt(d2)
        rho_z = math.sqrt(ob.radius * ob.radius - ob.beta_z)
        rho_f = math.sqrt(ob.rho_f2)
        # (with the speed cap's margin: where the cap stops the agent, nothing is left
        # of the inward part)
        w = ((d - rho_z) / (rho_f - rho_z) - _CAP_MARGIN) / (1.0 - _CAP_MARGIN)
        near.append((w, rx / d, ry / d))
    if not near:
        return fx, fy, phi, 1.0
    # The nearest obstacle last, so that its slide is the one that holds: in a narrow
    # gap, sliding along the far one after the near one pointed the field back into
    # the near one, where the cap held the agent still.
    near.sort(reverse=True)
    changed = False
    keep = 1.0
    for w, nx, ny in near:
        dot = fx * nx + fy * ny
        if w < 0.0:
            # Inside the margin the cap lets no inward heading move at all, and a
            # heading turning onto the tangent from inside only reaches it in the
            # limit: point the field out, by the depth and at least _PUSH_MIN (an
            # agent 2 nm inside, its heading on the tangent, stood still for good).
            depth = -w if -w > _PUSH_MIN else _PUSH_MIN
            push = depth * math.sqrt(fx * fx + fy * fy) - (dot if dot < 0.0 else 0.0)
            fx += push * nx
            fy += push * ny
            changed = True
            keep = 0.0
            continue
        if dot >= 0.0:
            continue
        k = 1.0 - w
        fx -= k * dot * nx
        fy -= k * dot * ny
        changed = True
        if w < keep:
            keep = w
    if changed and fx * fx + fy * fy > TINY:
        phi = math.atan2(fy, fx)
    return fx, fy, phi, keep


def _obstacle_cap(x: float, y: float, ct: float, st: float, u: float,
                  obstacles: Sequence[ObstacleGeom], period: float) -> float:
    """(25) for a static obstacle (a class-B of speed 0): moving towards an
    obstacle inside its blending zone, the closing speed scales down with the
    clearance left, to 0 at ϱ_Z. The plan (17) alone only steers: an agent arriving
    head-on, near the obstacle's rear axis where its field turns slowly, was
    measured grazing an obstacle by 3 mm before it had turned. And within one
    control period (``period``, s) it may close at most _CAP_PERIOD of the clearance
    left, whatever the blend: with a blending zone thinner than a period's travel
    (the 2 cm default under 0.4 m agents at 0.5 m/s) agents crossed it in one period
    and hit the obstacle."""
    reach = (u if u > 0.0 else -u) * period / _CAP_PERIOD
    for ob in obstacles:
        rx = x - ob.ox
        ry = y - ob.oy
        d2 = rx * rx + ry * ry
        if d2 >= ob.rho_f2:
            lim = ob.rho_z + reach
            if d2 >= lim * lim:
                continue  # beyond the blending zone and out of a period's reach
        j = rx * ct + ry * st  # > 0: heading away from the obstacle
        if u * j >= 0.0:
            continue  # moving away (or tangentially)
        r2 = ob.radius * ob.radius
        rho_z = math.sqrt(r2 - ob.beta_z)
        rho_f = math.sqrt(ob.rho_f2)
        d = math.sqrt(d2)
        # A hair short of ϱ_Z (_CAP_MARGIN of the blend): the closing speed decays
        # exponentially, and an agent held against an obstacle for long enough (by its
        # neighbours) came to rest at a clearance of exactly 0.0 after rounding, one
        # ulp from a collision.
        w = ((d - rho_z) / (rho_f - rho_z) - _CAP_MARGIN) / (1.0 - _CAP_MARGIN)
        # The closing speed |u|·|J|/d may be at most w·|u|: a glancing approach
        # keeps its speed, a head-on one stops at ϱ_Z.
        aj = abs(j)
        f = 0.0 if w <= 0.0 else w * d / aj
        # ... and |u|·|J|/d·period at most _CAP_PERIOD of the clearance left
        clear = d - rho_z - _CAP_MARGIN * (rho_f - rho_z)
        fp = 0.0 if clear <= 0.0 else clear * d * _CAP_PERIOD / (aj * period * abs(u))
        if fp < f:
            f = fp
        if f < 1.0:
            u *= f
    return u


def _end_heading_cap(x: float, y: float, theta: float, omega: float, period: float,
                     u: float, u_free: float, obstacles: Sequence[ObstacleGeom]) -> float:
    """The heading turns by ω·period within the period: the obstacle cap for where it
    ends too. Capped for the start heading only, agents pushed along obstacles by
    their neighbours touched them by up to 9.5 mm (docs/protocol.md §16). ``u`` is
    the speed capped for the start heading, ``u_free`` the same before any cap; the
    result is the smaller of the two caps of ``u_free`` (applied one after the other
    they compounded, and an agent on ϱ_Z crept at f² of its speed)."""
    th1 = theta + omega * period
    u_end = _obstacle_cap(x, y, math.cos(th1), math.sin(th1), u_free, obstacles, period)
    return u_end if abs(u_end) < abs(u) else u


def _held_u_eps(x: float, y: float, neighbours: Sequence[Neighbour], margin: float,
                inflate: bool, memory: Memory, d_c: float, hyst: float, u_c: float) -> float:
    """The u_iε decide's conflict update will hold this period, found ahead of it
    (from d_min), without changing ``memory``."""
    d_min = math.inf
    for nb in neighbours:
        rx = x - nb.x
        ry = y - nb.y
        de = math.sqrt(rx * rx + ry * ry) - margin - (nb.infl if inflate else 0.0)
        if de < d_min:
            d_min = de
    if memory.in_conflict:
        if d_min > d_c + hyst:
            return u_c
    elif d_min <= d_c:
        return u_c
    return memory.u_eps if memory.u_eps is not None else u_c


def _max_min(bounds: Sequence[tuple[bool, float, int, float]], low: float,
             high: float) -> float:
    """argmax over low ≤ u ≤ high of min_k w_k s_k(u), s_k the slack of bound k.

    ``bounds`` are (is_upper, value, level, weight); see _max_min_split.
    """
    ups = [(v, w) for up, v, _lev, w in bounds if up]
    los = [(v, w) for up, v, _lev, w in bounds if not up]
    return _max_min_split(ups, los, low, high)


_BIG = 1e300  # beyond this, _max_min_split leaves the search to the exhaustive loop
_FEW = 6  # up to this many upper × lower pairs, trying every candidate is faster (measured)


def _max_min_split(ups: Sequence[tuple[float, float]], los: Sequence[tuple[float, float]],
                   low: float, high: float) -> float:
    """argmax over low ≤ u ≤ high of min_k w_k s_k(u), s_k the slack of bound k:
    v_k − u for the upper bounds ``ups``, u − v_k for the lower bounds ``los``,
    each given as (v_k, w_k) in the order decide met them.

    The objective is concave and piecewise linear (upper bounds decrease in u,
    lower bounds increase), so its maximum is at an end of the interval or
    where an upper and a lower bound's weighted slacks are equal. The answer is
    the first of the candidates (low, high, then each upper × lower crossing
    in order) whose evaluated objective is largest, bit for bit what trying
    every candidate gives, without evaluating every one: rounding is monotone,
    so the evaluated A(u) = min over the upper bounds of w (v − u) is
    non-increasing in u and B(u), the same over the lower bounds, is
    non-decreasing, exactly. Over the sorted candidates "B ≤ A" then holds on a
    prefix and fails on the rest; the objective min(A, B) is B on the prefix
    and A on the rest, so its maximum is at the boundary, found by bisection,
    and the candidates that tie with it are those around it.

    protocol._fast.max_min returns the same, by trying every candidate (as
    _max_min_all); tests/unit/test_fast.py holds the two equal.
    """
    if len(ups) * len(los) <= _FEW or not -_BIG < low <= high < _BIG:
        return _max_min_all(ups, los, low, high)
    # (both lists are non-empty here)
    cands = [low, high]
    lp = []
    for vb, wb in los:
        if not (-_BIG < vb < _BIG and 0.0 <= wb < _BIG):
            return _max_min_all(ups, los, low, high)
        lp.append((wb * vb, wb))
    add = cands.append
    for va, wa in ups:
        if not (-_BIG < va < _BIG and 0.0 <= wa < _BIG):
            return _max_min_all(ups, los, low, high)
        pa = wa * va
        for pb, wb in lp:
            u = (pa + pb) / (wa + wb)
            if low < u < high:
                add(u)
    s = sorted(cands)
    n = len(s)
    inf = math.inf
    lo = 0
    hi = n
    fp = fs = -inf  # B at s[lo - 1] (B ≤ A there), A at s[lo] (B > A there)
    while lo < hi:
        mid = (lo + hi) >> 1
        u = s[mid]
        a = inf
        for v, w in ups:
            t = w * (v - u)
            if t < a:
                a = t
        b = inf
        for v, w in los:
            t = w * (u - v)
            if t < b:
                b = t
        if b <= a:
            lo = mid + 1
            fp = b
        else:
            hi = mid
            fs = a
    # The best value is the larger of fp (if lo > 0) and fs (if lo < n); the
    # candidates reaching it are the run of s around the boundary.
    if lo == n or (lo > 0 and fp >= fs):
        best = fp
        j = lo - 1
        while j > 0:
            u = s[j - 1]
            if u != s[j]:
                b = inf
                for v, w in los:
                    t = w * (u - v)
                    if t < b:
                        b = t
                if b != best:
                    break
            j -= 1
        u_lo = s[j]
        k = lo - 1 if lo == n or fs != best else lo
    else:
        best = fs
        u_lo = s[lo]
        k = lo
    if k >= lo:
        while k < n - 1:
            u = s[k + 1]
            if u != s[k]:
                a = inf
                for v, w in ups:
                    t = w * (v - u)
                    if t < a:
                        a = t
                if a != best:
                    break
            k += 1
    u_hi = s[k]
    for u in cands:
        if u_lo <= u <= u_hi:
            return u
    raise AssertionError("unreachable: the best candidate is among the candidates")


def _max_min_all(ups: Sequence[tuple[float, float]], los: Sequence[tuple[float, float]],
                 low: float, high: float) -> float:
    """_max_min_split by trying every candidate against every bound (for
    values too large, or not numbers, where its shortcut does not hold)."""
    cands = [low, high]
    for va, wa in ups:
        for vb, wb in los:
            u = (wa * va + wb * vb) / (wa + wb)
            if low < u < high:
                cands.append(u)
    best_u = low
    best = -math.inf
    for u in cands:
        worst = math.inf
        for v, w in ups:
            sl = w * (v - u)
            if sl < worst:
                worst = sl
        for v, w in los:
            sl = w * (u - v)
            if sl < worst:
                worst = sl
        if worst > best:
            best = worst
            best_u = u
    return best_u


def field_and_rate(x: float, y: float, vx: float, vy: float, goal: Goal,
                   neighbours: Sequence[Neighbour], params: Params,
                   obstacles: Sequence[ObstacleGeom] = (), bump: AgentBump | None = None,
                   geo: Sequence[tuple] | None = None, swirl: float = 0.0,
                   attract: bool = True) -> tuple[float, float, float, float]:
    """F*_i of (19) at r = (x, y), its direction φ and φ̇ along ṙ_i = (vx, vy).

    The attractive term is the unit static plan (17) (just (8) without
    obstacles); neighbours move with their known speed along their heading.
    φ̇ is analytic: (F* × Ḟ*) / ‖F*‖². Returns (F*_x, F*_y, φ, φ̇); φ is 0 and
    φ̇ 0 where F* vanishes. ``geo`` may carry (r_x, r_y, d, ·, v_x, v_y, weighs k_b,
    class-B, ·) per neighbour, already computed by the caller (decide). ``swirl`` (rad)
    turns class-A nodes counter-clockwise; decide passes ``params.swirl`` only while
    jammed. ``attract=False`` drops the goal term (an agent stepping aside).
    """
    prod = 1.0
    prod_dot_sum = 0.0  # Σ σ̇_j / (1 − σ_j), so that d/dt Π(1 − σ_j) = −Π · Σ
    saturated = False
    rep_x = rep_y = rep_dx = rep_dy = 0.0
    if neighbours:
        if bump is None:
            bump = AgentBump(params.d_r, params.d_c)
        d_r = bump.d_r
        d_c = bump.d_c
        ba, bb, bc, be = bump.a, bump.b, bump.c, bump.e
        if geo is None:
            geo = []
            for nb in neighbours:
                rx = x - nb.x
                ry = y - nb.y
                geo.append((rx, ry, math.sqrt(rx * rx + ry * ry), 0.0, nb.u * math.cos(nb.theta),
                            nb.u * math.sin(nb.theta), nb.is_b or nb.busy, nb.is_b, 0.0))
        prod, prod_dot_sum, saturated, rep_x, rep_y, rep_dx, rep_dy = _repulsion(
            geo, vx, vy, d_r, d_c, ba, bb, bc, be, params.k_b, swirl)
    if saturated or not attract:
        # Within d_r of a neighbour the blend (19) weighs the goal term by
        # Π(1 − σ_j) = 0: it is not computed (the static plan is the costly part).
        fx = fy = fdx = fdy = 0.0
    else:
        if obstacles:
            fx, fy, fdx, fdy = static_plan(x, y, goal.x, goal.y, goal.px, goal.py, obstacles,
                                           vx, vy)
            # (19) blends unit fields; (17) is not unit length in blending zones.
            n = math.sqrt(fx * fx + fy * fy)
            if n > TINY:
                gx = fx / n
                gy = fy / n
                proj = gx * fdx + gy * fdy
                fx, fy, fdx, fdy = gx, gy, (fdx - gx * proj) / n, (fdy - gy * proj) / n
        else:
            # (8) inlined (this is the hot path of every simulation): the unit dipole
            # G = F/‖F‖, F = 2(pᵀδ)δ − p‖δ‖², and Ġ = (Ḟ − G(GᵀḞ))/‖F‖.
            px = goal.px
            py = goal.py
            dx = x - goal.x
            dy = y - goal.y
            pr = px * dx + py * dy
            rr = dx * dx + dy * dy
            fx = 2.0 * pr * dx - px * rr
            fy = 2.0 * pr * dy - py * rr
            n = math.sqrt(fx * fx + fy * fy)
            if n > TINY:
                pv = px * vx + py * vy
                rv = dx * vx + dy * vy
                fdx = 2.0 * (pv * dx + pr * vx) - 2.0 * px * rv
                fdy = 2.0 * (pv * dy + pr * vy) - 2.0 * py * rv
                fx /= n
                fy /= n
                proj = fx * fdx + fy * fdy
                fdx = (fdx - fx * proj) / n
                fdy = (fdy - fy * proj) / n
            else:
                fx = fy = fdx = fdy = 0.0
            if not neighbours:
                if n <= TINY:
                    return 0.0, 0.0, 0.0, 0.0
                return fx, fy, math.atan2(fy, fx), fx * fdy - fy * fdx
    if saturated:
        prod = 0.0
        pdot = 0.0
    else:
        pdot = -prod * prod_dot_sum
    Fx = prod * fx + rep_x
    Fy = prod * fy + rep_y
    n2 = Fx * Fx + Fy * Fy
    if n2 <= TINY:
        return Fx, Fy, 0.0, 0.0
    Fdx = pdot * fx + prod * fdx + rep_dx
    Fdy = pdot * fy + prod * fdy + rep_dy
    return Fx, Fy, math.atan2(Fy, Fx), (Fx * Fdy - Fy * Fdx) / n2


def _speed_terms_py(neighbours: Sequence[Neighbour], x: float, y: float, ct: float, st: float,
                    gx: float, gy: float, d_m: float, d_c: float, d_eps: float, u_max: float,
                    eps_i: float, margin: float, inflate: bool, hyst: float, u_c: float,
                    u_eps: float, reach_b: float, band: set[str] | None,
                    tracks: dict | None) -> tuple:
    """decide()'s one pass over the neighbours: distances, the sets N_iA / N_iB, the flags
    b_i and µ_i, the safe speeds (24) and (25) as bounds on u, and what the rest of
    decide() needs of each neighbour (its geo item) and of all of them (the flags below).
    Puts every class-B's track in ``tracks`` when it is a dict; returns ``band``'s
    successor (None when ``band`` is None) with the rest, in the order decide unpacks.
    The reference of protocol._fast.speed_terms: a change here is a change there, or
    tests/unit/test_fast.py fails."""
    n_b = 0
    mu = False
    mu_b = False  # µ from a neighbour's true class-B, not only a silent class-A (the swirl)
    d_min = math.inf
    # per neighbour (r_x, r_y, d, d_e, v_x, v_y, weighs k_b, is class-B, its speed bound
    # if class-B else the share of (24) i takes): the field, the escape and the plane
    # choice need it
    geo = []
    ups: list[tuple[float, float]] = []  # upper bounds (value, weight), in neighbour order
    los: list[tuple[float, float]] = []  # lower bounds
    low = -u_max  # tightest bounds
    high = u_max
    a_low = -math.inf  # tightest class-A bounds: is one of them missed when squeezed?
    a_high = math.inf
    b_bound = False  # some class-B bound
    b_near = False  # some class-B within d_c: steer with k_omega_b
    true_b = False  # some class-B that is not a silent class-A (the swirl's gate)
    jam_near = False  # some jammed class-A within d_c (stepping aside)
    jam_first = "\U0010ffff"  # the smallest id among them
    busy_near = False  # some class-A within d_c busy with a class-B, closing in on i
    busy_ahead = False  # ... one of them ahead of i (moving forwards closes on it)
    blocked = False  # a standing silent body nearer than d_m (+ margin) to our goal (below)
    dead_near = False  # a standing silent body within d_c of us and of the goal (below)
    dead_seen = False  # ... one in view, within d_c of the goal
    dead_de = math.inf  # ... the nearest of them, and where it stands
    dead_x = dead_y = 0.0
    n_sat = 0
    n_closing_b = 0
    age_max = 0.0  # of the information behind any neighbour (the plane choice's gate)
    new_band: set[str] | None = set() if band is not None else None
    w_b = d_c - d_m
    w_a = d_eps - d_m
    closing = _CLOSING
    sqrt = math.sqrt
    cos = math.cos
    sin = math.sin
    geo_add = geo.append
    ups_add = ups.append
    los_add = los.append
    # (One unpacking of each Neighbour is cheaper than reading its fields by name.)
    for (nid, nbx, nby, th, nu, age, is_b, nbb, nnc, ubound, infl, busy, silent, njam,
         nbs) in neighbours:
        if age > age_max:
            age_max = age
        rx = x - nbx
        ry = y - nby
        d = sqrt(rx * rx + ry * ry)
        # Stale information: it may be this much nearer than it looks
        # (build_neighbours: bound × age of what is old about it).
        de = d - margin - (infl if inflate else 0.0)
        if de < d_min:
            d_min = de
        # Its velocity, once: the bounds, the field and the escape all need it.
        kvx = nu * cos(th)
        kvy = nu * sin(th)
        geo_add((rx, ry, d, de, kvx, kvy, is_b or busy, is_b,
                 ubound if is_b else (1.0 if nnc else eps_i)))
        if is_b:
            n_b += 1
            if tracks is not None:
                tracks[nid] = (nbx, nby, kvx, kvy, age)
            if not silent:
                true_b = True
            elif -_STANDING < nu < _STANDING:
                g2 = (nbx - gx) ** 2 + (nby - gy) ** 2
                if g2 < reach_b * reach_b:
                    blocked = True
                if g2 <= d_c * d_c:
                    dead_seen = True  # (keeps homing past it going: below)
                    if de <= d_c:
                        dead_near = True
                    if de < dead_de:
                        dead_de = de
                        dead_x = nbx
                        dead_y = nby
            if de > d_c:
                continue
            b_near = True
            if rx * kvx + ry * kvy > closing * d:
                n_closing_b += 1  # closing in on i faster than _CLOSING
            jk = rx * ct + ry * st  # J = r_kiᵀ η_i (r_ki = r_i − r_k)
            if -TINY < jk < TINY:
                n_sat += 1
                continue
            u_s = ubound * d_c / jk  # (25): u_is|o = u_o d_c / (r_ioᵀ η_i)
            if u_s > u_max or u_s < -u_max:
                # Saturate before blending: moving almost tangentially (J → 0),
                # (25) blows up and would cancel u_ic in the blend, parking the
                # agent beside the class-B instead of letting it slide past.
                u_s = u_max if u_s > 0.0 else -u_max
                n_sat += 1
            w = (de - d_m) / w_b
            if w < 0.0:
                w = 0.0
            v = u_c * w + u_s * (1.0 - w)
            if v > u_max or v < -u_max:
                v = u_max if v > 0.0 else -u_max
                n_sat += 1
            b_bound = True
        else:
            if nbb:
                mu = True
                if not nbs:
                    mu_b = True
                if not nbs and de <= d_c and rx * kvx + ry * kvy > closing * d:
                    busy_near = True
                    if rx * ct + ry * st <= 0.0:
                        busy_ahead = True
            if njam and de <= d_c:
                jam_near = True
                if nid < jam_first:
                    jam_first = nid
            if band is not None:
                if de > (d_eps + hyst if nid in band else d_eps):
                    continue
                new_band.add(nid)
            elif de > d_eps:
                continue
            jk = rx * ct + ry * st
            if -TINY < jk < TINY:
                n_sat += 1
                continue
            # (24): u_is|k = u_k r_kiᵀη_k / r_kiᵀη_i, of which i takes the share ε_i
            # (a neighbour that will not help gets none: share 1)
            u_s = (1.0 if nnc else eps_i) * (rx * kvx + ry * kvy) / jk
            w = (de - d_m) / w_a
            if w < 0.0:
                w = 0.0
            elif w > 1.0:
                w = 1.0
            # Away from the neighbour the bound relaxes to "none" at d_ε.
            v = (u_eps if jk < 0.0 else -u_max) * w + u_s * (1.0 - w)
            if v > u_max or v < -u_max:
                v = u_max if v > 0.0 else -u_max
                n_sat += 1
            if jk < 0.0:
                if v < a_high:
                    a_high = v
            elif v > a_low:
                a_low = v
        # For the squeeze case: how much u moves this distance (|J|/d), and
        # how near the neighbour already is to d_m.
        if jk < 0.0:
            wgt = (-jk / d if d > TINY else 1.0) / ((de - d_m if de > d_m else 0.0) + 0.05)
            ups_add((v, wgt))
            if v < high:
                high = v
        else:
            wgt = (jk / d if d > TINY else 1.0) / ((de - d_m if de > d_m else 0.0) + 0.05)
            los_add((v, wgt))
            if v > low:
                low = v
    return (geo, ups, los, low, high, a_low, a_high, n_b, mu, mu_b, d_min, b_bound, b_near,
            true_b, jam_near, jam_first, busy_near, busy_ahead, blocked, dead_near, dead_seen,
            dead_x, dead_y, n_sat, n_closing_b, age_max, new_band)


def _repulsion_py(geo: Sequence[tuple], vx: float, vy: float, d_r: float, d_c: float,
                  ba: float, bb: float, bc: float, be: float, k_b: float,
                  swirl: float) -> tuple[float, float, bool, float, float, float, float]:
    """field_and_rate's neighbour terms of (19)-(21): (Π(1 − σ_j), Σ σ̇_j / (1 − σ_j),
    whether some neighbour is within d_r, the repulsion and its rate, x and y).
    The reference of protocol._fast.repulsion: a change here is a change there, or
    tests/unit/test_fast.py fails."""
    prod = 1.0
    prod_dot_sum = 0.0
    saturated = False
    rep_x = rep_y = rep_dx = rep_dy = 0.0
    if swirl:
        sw_c = math.cos(swirl)
        sw_s = math.sin(swirl)
    for rx, ry, d, _de, kvx, kvy, heavy, is_b, _s in geo:
        if d > d_c or d < TINY:
            continue
        nx = rx / d
        ny = ry / d
        wx = vx - kvx  # relative velocity ṙ_i − ṙ_j
        wy = vy - kvy
        ddot = nx * wx + ny * wy
        if d < d_r:
            s = 1.0
            sdot = 0.0
            saturated = True
        else:
            s = ((ba * d + bb) * d + bc) * d + be
            sdot = ((3.0 * ba * d + 2.0 * bb) * d + bc) * ddot
            free = 1.0 - s
            prod *= free
            if s < 1.0:
                prod_dot_sum += sdot / free
        if heavy:
            # A class-B will not turn away: its repelling node weighs k_b. Nor will
            # a class-A whose own message said nc (busy with a class-B, or
            # squeezed): it weighs the same. Measured on paper-20-classB, 144
            # ideal-channel variants with perturbed starts plus 80 impaired runs:
            # 40 + 24 violating runs without this, 22 + 14 with it
            # (docs/reliability.md §4.2). Only the message's own flag counts, not
            # the nc we assume for an old message or a class-B near it: with
            # every assumed nc too it was 27 + 31.
            s *= k_b
            sdot *= k_b
        if swirl and not is_b:
            # Turned by the swirl angle (the same for both of a pair, so they circle)
            tx = (wx - nx * ddot) / d
            ty = (wy - ny * ddot) / d
            mx = sw_c * nx - sw_s * ny
            my = sw_s * nx + sw_c * ny
            rep_x += s * mx
            rep_y += s * my
            rep_dx += sdot * mx + s * (sw_c * tx - sw_s * ty)
            rep_dy += sdot * my + s * (sw_s * tx + sw_c * ty)
            continue
        rep_x += s * nx
        rep_y += s * ny
        rep_dx += sdot * nx + s * (wx - nx * ddot) / d
        rep_dy += sdot * ny + s * (wy - ny * ddot) / d
    return prod, prod_dot_sum, saturated, rep_x, rep_y, rep_dx, rep_dy


# --- the kernel ------------------------------------------------------------------------
# _guard, _escape_plan, _plan_clearance_py, _max_min_split, _repulsion_py, _unreversed and
# _speed_terms_py above are the reference; protocol/_fast.c is their compiled
# transcription (the same float operations in the same order, so the same results bit for
# bit: tests/unit/test_fast.py), built at install where a C compiler is found. The two
# searches are two thirds of decide()'s cost in a crowd with a class-B, the pass over the
# neighbours most of the rest, and interpreted Python cannot bring them within its budget
# (docs/benchmarks.md). decide calls whichever is bound here.
KERNELS = ("c", "python")

try:
    from protocol import _fast
except ImportError:  # built without a C compiler: the reference alone
    _fast = None


def _configure_fast() -> None:
    """Hand the searches' constants to protocol._fast (again after a test changes one)."""
    if _fast is not None:
        _fast.configure(_GUARD_OK, _GUARD_ENOUGH, _PLAN_ENOUGH, _PLAN_A_HORIZON, _TWO_PI, TINY,
                        _GRID36, _STANDING, _CLOSING)


_configure_fast()


def _guard_c(theta: float, u: float, omega: float, geo: Sequence[tuple], params: Params,
             margin: float, period: float, horizon: float) -> tuple[float, float] | None:
    step = period if period < horizon else horizon
    return _fast.guard(theta, u, omega, geo, params.d_m + margin, step, horizon - step,
                       params.u_max, params.omega_max)


def _unreversed_c(neighbours: Sequence[Neighbour], geo: list[tuple],
                  memory: Memory) -> list[tuple]:
    out, memory.vel = _fast.unreversed(neighbours, geo, memory.vel)
    return out


# what decide calls, per kernel: the guard, the escape plan, one move's plan clearance,
# the squeeze's max-min, the field's neighbour terms, the guard's view of reversals, the
# speed law's pass over the neighbours
_KERNEL = {
    "python": (_guard, _escape_plan, _plan_clearance_py, _max_min_split, _repulsion_py,
               _unreversed, _speed_terms_py),
    "c": None if _fast is None else (_guard_c, _fast.escape_plan, _fast.plan_clearance,
                                     _fast.max_min, _fast.repulsion, _unreversed_c,
                                     _fast.speed_terms),
}
(_guard_search, _escape_search, _plan_clearance, _max_min_search, _repulsion,
 _unreversed_search, _speed_terms) = _KERNEL["python"]
_kernel = "python"


def set_kernel(name: str) -> None:
    """Run decide()'s two searches on ``name``: "c" (protocol._fast, the default where it
    was built) or "python" (the reference). Both give the same decisions; "c" is faster.
    Raises ValueError for another name, or "c" where the install built no protocol._fast."""
    global _guard_search, _escape_search, _plan_clearance, _max_min_search, _repulsion
    global _unreversed_search, _speed_terms, _kernel
    if name not in _KERNEL:
        raise ValueError(f"kernel {name!r} is not one of {', '.join(KERNELS)}")
    fns = _KERNEL[name]
    if fns is None:
        raise ValueError("kernel 'c' was not built at install (no C compiler found then); "
                         "reinstall with one, or use 'python'")
    (_guard_search, _escape_search, _plan_clearance, _max_min_search, _repulsion,
     _unreversed_search, _speed_terms) = fns
    _kernel = name


def kernel() -> str:
    """The kernel decide()'s searches run on: "c" or "python"."""
    return _kernel


def kernel_built() -> bool:
    """Whether the install built protocol._fast (the "c" kernel)."""
    return _KERNEL["c"] is not None


def kernel_from_env(env: Mapping[str, str]) -> str:
    """Apply ``env["ZFLEET_KERNEL"]`` (the CLIs pass os.environ) when it is set and not
    empty; return the kernel in use. Raises ValueError naming the variable."""
    name = env.get("ZFLEET_KERNEL", "")
    if name:
        try:
            set_kernel(name)
        except ValueError as e:
            raise ValueError(f"ZFLEET_KERNEL: {e}") from None
    return _kernel


if _fast is not None:
    set_kernel("c")
