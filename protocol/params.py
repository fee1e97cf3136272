"""Protocol parameters (paper notation) and the runtime's robustness knobs.

Lengths in metres, times in seconds, speeds in m/s, angular rates in rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


def _floats(obj: object) -> None:
    """Store the float fields given as ints (``Params(u_max=1)``) as floats: decide's
    compiled searches return floats, and its pure-Python reference would hand an int
    back where it passes a parameter through."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if f.type == "float" and type(v) is int:
            object.__setattr__(obj, f.name, float(v))


@dataclass(frozen=True, slots=True)
class Params:
    """Parameters of the coordination protocol, Section V of the paper."""

    rho: float = 0.4  # m, agent radius ϱ (all agents share it)
    rho_eps: float = 0.0  # m, clearance ϱ_ε to static obstacles
    d_m: float = 0.8  # m, minimum allowed centre-to-centre separation
    d_r: float = 1.0  # m, inner edge of the blending band of (21)
    d_c: float = 1.2  # m, conflict distance: outer edge of (21)
    R_c: float = 1.25  # m, sensing / communication radius
    epsilon: float = 0.05  # m, d_ε = d_r − epsilon
    epsilon_i: float = 0.5  # 1, share of the safe speed taken at d_m, 0 < ε_i < 1
    k_u: float = 0.5  # m/s, nominal speed gain: u_c = k_u tanh(‖r − r_g‖)
    k_omega: float = 2.5  # 1/s, heading gain of (18)/(26)
    u_max: float = 1.0  # m/s, actuator limit |u|
    omega_max: float = 10.0  # rad/s, actuator limit |ω|
    hysteresis: float = 0.0  # m, Remark 9 band on the d_c and d_ε switches (0 = off)
    # 1, weight of a class-B neighbour's repelling node (20) in the field (19);
    # 1 is the paper. A class-B will not turn away, so the agent's heading must
    # turn away from it first: 2 measured best on crowds crossed by class-B traffic.
    k_b: float = 2.0
    # 1/s, heading gain of (26) while a class-B is within d_c: the larger of this
    # and k_omega (0 = k_omega always). The speed law only acts along the heading,
    # and a class-B crosses the band [d_m, d_c] in about 1.3 s; at k_omega = 2.5 the
    # heading lags the field by 0.4 s of that (docs/protocol.md §13).
    k_omega_b: float = 4.0
    # 1, below this field strength ‖F*‖ the feed-forward φ̇ of (26) fades in
    # proportion (0 = the paper's (26) as is)
    phi_dot_fade: float = 0.5
    # m, arrival latch: within this of the goal the nominal speed is 0. The goal
    # of the dipole field (8) is unstable along its own axis ahead of it, so an
    # agent left with u = k_u tanh(‖δ‖) > 0 creeps away from it exponentially.
    goal_radius: float = 0.02
    # rad, once jammed (below), class-A repelling nodes (20) turn counter-clockwise
    # by this angle (0 = the paper's radial node always). Every pair then circles its
    # midpoint the same way, a roundabout: a symmetric crowd (a circle swap) flows
    # round instead of jamming head-on. Never while a true class-B is sensed or a
    # neighbour reports one (µ); a class-A that merely fell silent does not count.
    swirl: float = 0.5
    # s, "jammed": this long in a conflict without getting 0.1 m nearer the goal
    # (0 = swirl always). Also how long a lone agent among obstacles may orbit within
    # 2.5 rho of its goal without getting 0.25 rho nearer before it homes (0 = at once)
    jam_time: float = 5.0
    # m/s, a parked agent with a jammed class-A neighbour within d_c drives away from
    # its neighbours at this speed, to let it through (0 = parked agents never move
    # on their own, the paper). Not with a class-B within R_c (a silent class-A does
    # not count). 0.5, not 0.25: 30 agents in a 10 m square (goals 1.3 m apart, 192
    # seeds, 200 s), everyone arrived in 191 runs against 183 (docs/protocol.md §8).
    yield_speed: float = 0.5

    def __post_init__(self) -> None:
        _floats(self)

    @property
    def d_eps(self) -> float:
        """d_ε = d_r − ε (m)."""
        return self.d_r - self.epsilon

    def problems(self) -> list[tuple[str, str]]:
        """Every inconsistency as (field, message); empty when valid."""
        out: list[tuple[str, str]] = []
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                out.append((f.name, f"must be a finite number, got {v!r}"))
        if out:
            return out
        for name in ("rho", "d_m", "d_r", "d_c", "R_c", "epsilon", "k_u", "k_omega",
                     "u_max", "omega_max", "k_b"):
            if getattr(self, name) <= 0:
                out.append((name, f"must be > 0, got {getattr(self, name)}"))
        if self.rho_eps < 0:
            out.append(("rho_eps", f"must be >= 0, got {self.rho_eps}"))
        if self.k_omega_b < 0:
            out.append(("k_omega_b", f"must be >= 0, got {self.k_omega_b}"))
        if self.phi_dot_fade < 0:
            out.append(("phi_dot_fade", f"must be >= 0, got {self.phi_dot_fade}"))
        if not -math.pi / 2 < self.swirl < math.pi / 2:
            out.append(("swirl", f"must be in (-pi/2, pi/2) rad, got {self.swirl}"))
        if self.jam_time < 0:
            out.append(("jam_time", f"must be >= 0, got {self.jam_time}"))
        if not 0 <= self.yield_speed <= self.u_max:
            out.append(("yield_speed", f"must be in [0, u_max = {self.u_max}] m/s, "
                        f"got {self.yield_speed}"))
        if self.goal_radius < 0:
            out.append(("goal_radius", f"must be >= 0, got {self.goal_radius}"))
        if self.hysteresis < 0:
            out.append(("hysteresis", f"must be >= 0, got {self.hysteresis}"))
        if not (self.d_m < self.d_r < self.d_c <= self.R_c):
            out.append(("d_m", f"need d_m < d_r < d_c <= R_c, got d_m={self.d_m}, "
                        f"d_r={self.d_r}, d_c={self.d_c}, R_c={self.R_c}"))
        if self.d_m < 2 * self.rho:
            out.append(("d_m", f"must be >= 2*rho = {2 * self.rho:.12g} (bodies would touch)"))
        if not self.d_m < self.d_eps:
            out.append(("epsilon", "need d_m < d_r - epsilon, got d_r - epsilon = "
                        f"{self.d_eps:.12g}"))
        if not 0.0 < self.epsilon_i < 1.0:
            out.append(("epsilon_i", f"must be in (0, 1), got {self.epsilon_i}"))
        if self.k_u > self.u_max:
            out.append(("k_u", f"must be <= u_max = {self.u_max}, got {self.k_u} (the nominal "
                                "speed: lower it with u_max)"))
        return out


@dataclass(frozen=True, slots=True)
class Robust:
    """How the runtime stays safe with old information (our addition to the paper)."""

    def __post_init__(self) -> None:
        _floats(self)

    # s, a sensed class-A neighbour silent this long is treated as class-B
    stale_timeout: float = 0.5
    inflate: bool = True  # shrink distances by (speed bound) × age of the information
    # 1, world mode: the pose is sensed fresh and only the message is old; the
    # distance is shrunk by this share of u_max × the message's age
    comm_inflation: float = 0.5
    # s, a neighbour whose last message is older than this is not counted on to
    # cooperate: we take full responsibility for the pair (share 1, not ε_i)
    trust_age: float = 0.3
    infer_nc: bool = True  # a class-A with a class-B within its R_c is assumed busy with it
    # m/s, a silent class-A is bounded by its sensed speed (re-read every period) plus
    # this (≤ u_max); 0.2, the default until 2026-12-19, kept agents off goals near a
    # dead robot (docs/reliability.md §4.3)
    silent_margin: float = 0.0
    predict: bool = True  # dead-reckon neighbours forward by the age of their information
    margin: float = 0.0  # m, extra margin added to d_m inside the decision function
    brake_on_miss: bool = True  # an agent that misses its own control deadline commands u = 0
    # 1/s, > 0: while a class-B bound is active (and see plane_age), choose heading and
    # speed together as the velocity nearest the nominal one that meets every bound as
    # a half-plane, a class-B's as a barrier u_o − γ (d̃ − d_m); 0 = off, the paper's
    # speed law alone (docs/reliability.md §2)
    plane_gamma: float = 1.0
    # s, the plane choice starts once some neighbour's information is this old while a
    # class-B is within R_c, and stays on until none is; 0 = always. On a
    # perfect channel a message is one control period old (0.05 s in the bundled
    # scenarios), and there the plane choice made no measurable difference.
    plane_age: float = 0.075
    # s, > 0: the guard. While a class-B is within d_c, a command predicted (neighbours
    # at constant velocity, ours held for a period) to bring any neighbour nearer than
    # d_m within this horizon is replaced by the best of a small (u, ω) grid; 0 = off
    # (docs/reliability.md §2, the guard)
    guard_horizon: float = 0.4
    # the guard predicts a class-A neighbour whose velocity turned against the one it
    # had in the last period at the mean of the two: two guarded agents facing each
    # other otherwise reverse and advance in antiphase, each safe against the other's
    # last move (docs/reliability.md §2, the guard)
    guard_reversals: bool = True
    # s, > 0: the pincer escape plans its way out. Of 36 directions × {½, 1} u_max, each
    # reached by turning in place and then driving straight, it takes the one whose
    # nearest approach to every class-B over this horizon (at their sensed velocities;
    # class-A over 0.8 s) is the largest, the fastest and least turning among equals, and
    # drives it at its speed. The class-B scored include those sensed in the last this
    # many s and out of view now (Memory.tracks). 0 = the heading that opens the
    # distances fastest, at the speed law's speed (docs/reliability.md §2, the pincer
    # escape)
    escape_horizon: float = 5.0
    # s, > 0: with each control the agent sends its decision rolled forward this far
    # (protocol.contingency), and the world plays it while that agent's controls are
    # late, then brakes; 0 = no plan: the world holds the last command for 0.2 s, then
    # brakes (docs/multihost.md)
    plan_horizon: float = 1.0

    def problems(self) -> list[tuple[str, str]]:
        out: list[tuple[str, str]] = []
        for name in ("stale_timeout", "margin", "comm_inflation", "trust_age", "silent_margin",
                     "plane_gamma", "plane_age", "guard_horizon", "escape_horizon",
                     "plan_horizon"):
            v = getattr(self, name)
            if (not isinstance(v, (int, float)) or isinstance(v, bool)
                    or not math.isfinite(v) or v < 0):
                out.append((name, f"must be a finite number >= 0, got {v!r}"))
        for name in ("inflate", "predict", "brake_on_miss", "infer_nc", "guard_reversals"):
            if not isinstance(getattr(self, name), bool):
                out.append((name, f"must be true or false, got {getattr(self, name)!r}"))
        return out
