"""The world's physics, shared by the world process and the in-process simulator:
true poses, kinematics at dt, class-B motion, onboard sensing (who is within
R_c of whom), the safety record, arrivals, path lengths and the trajectory.

It knows nothing about how controls arrive (Zenoh or a function call) or how
agent-to-agent messages travel (that is ``world.channel``). It does own what a
robot does while its controls are late (``late_command``): that is the robot's
own watchdog, the same whichever way the controls failed to come.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from protocol.classify import KINDS, classify_pair
from protocol.scenario import Scenario
from world.kinematics import unicycle_step
from world.record import TrajectoryRecorder, save_trajectory, save_trajectory_csv
from world.safety import SafetyRecord
from world.summary import Arrivals, build_summary, per_agent_table, write_summary

# Up to this many commands at once, set_controls clips them in Python: faster than
# numpy's per-call overhead (measured: 14 against 17 µs at 30, 5 against 28 µs at 1).
_PY_CONTROLS = 64

HOLD = 0.2  # s, a robot whose controls are late and came with no plan keeps its last one this long
PLANNED, HELD, BRAKED = range(3)  # late_command's how


def hold_periods(period: float) -> int:
    """Control periods of ``HOLD`` at ``period`` s (at least one)."""
    return max(1, round(HOLD / period))


def late_command(u: float, omega: float, plan: tuple[float, ...], lag: int,
                 hold: int) -> tuple[float, float, int]:
    """What a robot does ``lag`` ≥ 1 periods after the period of its last command
    (u, ω), which came with ``plan`` (flat u₁, ω₁, ...: protocol.contingency):
    returns (u, ω, PLANNED | HELD | BRAKED).

    It plays the plan, the agent's own decision rolled forward from what it knew:
    braking would stop one backing away from a class-B in its path
    (docs/multihost.md). Without a plan, or past a plan shorter than ``hold``
    periods, it keeps the last command it has, which is also what its neighbours
    were told, for ``hold`` periods; then it brakes.
    """
    if 0 < 2 * lag <= len(plan):
        return plan[2 * lag - 2], plan[2 * lag - 1], PLANNED
    if 0 < lag <= hold:
        if plan:
            return plan[-2], plan[-1], HELD
        return u, omega, HELD
    return 0.0, 0.0, BRAKED


class WorldCore:
    """True state of every body and the measurements taken on it."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        p = scenario.params
        agents = scenario.agents
        self.ids = [a.id for a in agents]
        self.index = {a.id: k for k, a in enumerate(agents)}
        self.classes = [a.cls for a in agents]
        self.is_a = np.array([c == "A" for c in self.classes], dtype=bool)
        self.a_idx = np.nonzero(self.is_a)[0]
        self.b_idx = np.nonzero(~self.is_a)[0]
        # set_controls' usual rows, as a slice where they are contiguous (no index
        # array built from a list on every call)
        self._a_list = self.a_idx.tolist()
        lo = self._a_list[0] if self._a_list else 0
        self._a_rows: slice | np.ndarray = (
            slice(lo, lo + len(self._a_list))
            if self._a_list == list(range(lo, lo + len(self._a_list))) else self.a_idx)
        self.n = len(agents)
        self.poses = np.array([a.start for a in agents], dtype=float).reshape(self.n, 3)
        self._next = np.empty_like(self.poses)
        goals = np.full((self.n, 3), np.nan)
        for k, a in enumerate(agents):
            if a.goal is not None:
                goals[k] = a.goal
        self.goals = goals
        self.controls = np.zeros((self.n, 2))
        # Class-B bodies follow their scenario motion (constant speed and turn rate).
        for k in self.b_idx:
            a = agents[k]
            self.controls[k] = (a.speed, a.turn_rate)
        self.b_speed = {agents[k].id: float(agents[k].speed) for k in self.b_idx}
        self.dt = scenario.sim.dt
        self.t = 0.0
        self.tick = 0  # integration steps done
        obstacles = [(o.center[0], o.center[1], o.radius) for o in scenario.obstacles]
        self.obstacles = obstacles
        rng = scenario.channel.range if scenario.channel.range is not None else p.R_c
        self.sense_radius = p.R_c
        self.safety = SafetyRecord(self.ids, self.classes, p.rho, p.d_m, obstacles,
                                   cutoff=max(2.0 * p.d_m, p.R_c, rng) + 1e-9)
        self.recorder = TrajectoryRecorder(self.ids, self.classes, goals, self.poses.copy(),
                                           capacity_hint=int(scenario.sim.duration
                                                             / scenario.sim.record_every) + 2)
        self.arrivals = Arrivals(goals[self.a_idx], scenario.sim.goal_tolerance)
        self.path = np.zeros(self.n)
        self.record_every = max(1, round(scenario.sim.record_every / self.dt))
        self._pairs = self.safety.update(0.0, self.poses)
        self.recorder.add_pose(0.0, self.poses)
        self.recorder.add_min_distance(0.0, self.safety.last_d_aa, self.safety.last_d_ab)
        self.safety.observe_far(self.poses)
        self.arrivals.update(0.0, self.poses[self.a_idx, :2])
        self.u_max = p.u_max
        self.omega_max = p.omega_max
        # For stall detection: where each class-A agent was 10 s ago.
        self._stall_window = 10.0
        self._stall_mark = (0.0, self.poses[self.a_idx, :2].copy())
        self.stalled: list[str] = []
        # Definitions 4–7 over close pairs at every recorded instant (telemetry).
        self.encounters = dict.fromkeys(KINDS, 0)
        self.d_c = p.d_c
        self._killed: set[int] = set()
        self._paused: set[int] = set()

    # -- process faults ---------------------------------------------------------
    def note_process_fault(self, kind: str, targets: Any) -> None:
        """A kill, pause, resume or restart of class-A processes, as the safety
        record sees it: a robot whose process is stopped avoids no one, so with a
        class-B it makes a pair that is not counted (world.safety). Other kinds
        and ids that are not class-A are ignored."""
        for aid in targets:
            k = self.index.get(aid)
            if k is None or not self.is_a[k]:
                continue
            if kind == "kill":
                self._killed.add(k)
            elif kind == "pause":
                self._paused.add(k)
            elif kind == "resume":
                self._paused.discard(k)
            elif kind == "restart":
                self._killed.discard(k)
                self._paused.discard(k)
            else:
                continue
            self.safety.set_avoiding(k, k not in self._killed and k not in self._paused)

    # -- controls ---------------------------------------------------------------
    def set_control(self, k: int, u: float, omega: float) -> None:
        """Apply an agent's command, clipped to the actuator limits (the robot's own)."""
        if not (math.isfinite(u) and math.isfinite(omega)):
            u = omega = 0.0
        self.controls[k, 0] = max(-self.u_max, min(self.u_max, u))
        self.controls[k, 1] = max(-self.omega_max, min(self.omega_max, omega))

    def set_controls(self, idx: list[int], u: list[float], omega: list[float]) -> None:
        """Vectorised ``set_control`` for many agents at once (the simulator's path):
        the same rule, a non-finite command stops the robot. Per agent in Python for
        a small fleet, in numpy for a large one: np.clip and np.nan_to_num alone cost
        40 µs a call in their Python wrappers, a third of a one-agent simulation."""
        n = len(idx)
        if len(u) != n or len(omega) != n:
            raise ValueError(f"set_controls: {n} agents but {len(u)} u and {len(omega)} ω")
        if not n:
            return
        um = self.u_max
        om = self.omega_max
        if n <= _PY_CONTROLS:
            isfinite = math.isfinite
            flat: list[float] = []
            put = flat.append
            for uc, wc in zip(u, omega, strict=True):
                if not (isfinite(uc) and isfinite(wc)):
                    uc = wc = 0.0
                put(um if uc > um else -um if uc < -um else uc)
                put(om if wc > om else -om if wc < -om else wc)
            # one flat array, then one fancy-indexed write: numpy converts a list of
            # pairs row by row (measured at 30: 4 against 9 µs)
            rows = np.array(flat).reshape(n, 2)
            if type(idx) is list and idx == self._a_list:  # every class-A agent, in order
                self.controls[self._a_rows] = rows
            else:
                self.controls[idx] = rows
            return
        uu = np.array(u, dtype=float)
        ww = np.array(omega, dtype=float)
        ok = np.isfinite(uu)
        ok &= np.isfinite(ww)
        if not ok.all():
            uu[~ok] = 0.0
            ww[~ok] = 0.0
        np.minimum(uu, um, out=uu)
        np.maximum(uu, -um, out=uu)
        np.minimum(ww, om, out=ww)
        np.maximum(ww, -om, out=ww)
        self.controls[idx, 0] = uu
        self.controls[idx, 1] = ww

    # -- time -------------------------------------------------------------------
    def advance(self, n_steps: int) -> None:
        """Integrate ``n_steps`` steps of dt under the current (held) controls."""
        dt = self.dt
        speed = np.abs(self.controls[:, 0]) * dt
        for _ in range(n_steps):
            unicycle_step(self.poses, self.controls, dt, out=self._next)
            self.poses, self._next = self._next, self.poses
            self.tick += 1
            self.t = self.tick * dt
            self.path += speed
            self._pairs = self.safety.update(self.t, self.poses)
            self.recorder.add_min_distance(self.t, self.safety.last_d_aa, self.safety.last_d_ab)
            if self.tick % self.record_every == 0:
                self.recorder.add_pose(self.t, self.poses)
                self.safety.observe_far(self.poses)
                self._classify()
        self.arrivals.update(self.t, self.poses[self._a_rows, :2])
        t0, xy0 = self._stall_mark
        if self.t - t0 >= self._stall_window:
            self._check_stall(xy0)
            self._stall_mark = (self.t, self.poses[self.a_idx, :2].copy())

    def _classify(self) -> None:
        I, J, D = self._pairs
        if not D.size:
            return
        pose = self.poses
        u = self.controls[:, 0]
        is_a = self.is_a
        for i, j, d in zip(I.tolist(), J.tolist(), D.tolist(), strict=True):
            if d <= self.d_c and (is_a[i] or is_a[j]):
                kind = classify_pair(pose[i, 0], pose[i, 1], pose[i, 2], u[i],
                                     pose[j, 0], pose[j, 1], pose[j, 2], u[j])
                self.encounters[kind] += 1

    def _check_stall(self, xy0: np.ndarray) -> None:
        xy = self.poses[self.a_idx, :2]
        moved = np.hypot(*(xy - xy0).T)
        stuck = (moved < 0.05) & ~self.arrivals.inside
        self.stalled = [self.ids[self.a_idx[k]] for k in np.nonzero(stuck)[0]]

    # -- sensing ----------------------------------------------------------------
    def neighbours_of(self) -> dict[int, list[int]]:
        """Bodies within R_c of each body, from the last safety sweep."""
        I, J, D = self._pairs
        rc = self.sense_radius
        out: dict[int, list[int]] = {}
        for i, j, d in zip(I.tolist(), J.tolist(), D.tolist(), strict=True):
            if d <= rc:
                out.setdefault(i, []).append(j)
                out.setdefault(j, []).append(i)
        return out

    def pair_distances(self) -> dict[tuple[int, int], float]:
        I, J, D = self._pairs
        return {(i, j): d for i, j, d in zip(I.tolist(), J.tolist(), D.tolist(), strict=True)}

    @property
    def min_distance_so_far(self) -> float:
        return min(self.safety.min_aa, self.safety.min_ab)

    def not_converged(self, final: np.ndarray) -> list[dict[str, Any]]:
        """Each class-A agent not within tolerance of its goal at the end: how far off,
        when it had first got there (None: never), and the body nearest to it then (within
        the safety sweep's cutoff; None beyond): a class-B passing over a parked agent's
        goal at the end of a run, a neighbour holding it off, or nothing near at all; and
        the body nearest the goal within d_m of it, if any (None: the goal is free): while
        one stands there nobody can stand on the goal itself without a violation (nor
        within goal_tolerance of it, if it is nearer than d_m - goal_tolerance); and
        whether a fault has its process stopped at the end ("killed", "paused", None)."""
        I, J, D = self._pairs
        near: dict[int, tuple[float, int]] = {}
        for i, j, d in zip(I.tolist(), J.tolist(), D.tolist(), strict=True):
            if d < near.get(i, (math.inf, -1))[0]:
                near[i] = (d, j)
            if d < near.get(j, (math.inf, -1))[0]:
                near[j] = (d, i)
        d_m = self.scenario.params.d_m
        out = []
        for row, k in enumerate(self.a_idx.tolist()):
            if self.arrivals.inside[row]:
                continue
            first = self.arrivals.first[row]
            d, j = near.get(k, (math.inf, -1))
            on_goal = np.hypot(self.poses[:, 0] - self.goals[k, 0],
                               self.poses[:, 1] - self.goals[k, 1])
            on_goal[k] = math.inf
            g = int(np.argmin(on_goal)) if len(on_goal) > 1 else -1
            taken = g >= 0 and bool(on_goal[g] < d_m)
            out.append({"id": self.ids[k],
                        "final_distance_to_goal": round(float(final[row]), 6),
                        "first_arrival": None if math.isnan(first) else round(float(first), 6),
                        "nearest": self.ids[j] if j >= 0 else None,
                        "nearest_distance": round(d, 6) if j >= 0 else None,
                        "goal_taken_by": self.ids[g] if taken else None,
                        "goal_taken_distance": round(float(on_goal[g]), 6) if taken else None,
                        "stopped": ("killed" if k in self._killed else
                                    "paused" if k in self._paused else None)})
        return out

    # -- results ----------------------------------------------------------------
    def summary(self, *, mode: str, messages: dict[str, Any], runtime: dict[str, Any],
                extra: dict[str, Any] | None = None) -> dict[str, Any]:
        sc = self.scenario
        a = self.a_idx
        final = np.hypot(self.poses[a, 0] - self.goals[a, 0], self.poses[a, 1] - self.goals[a, 1])
        per_agent = per_agent_table([self.ids[k] for k in a], final,
                                    self.safety.per_agent_min[a], self.path[a],
                                    self.arrivals.first)
        ex = {"stalled": list(self.stalled), "seed": sc.sim.seed,
              "encounters": dict(self.encounters),
              "not_converged": self.not_converged(final)}
        if self.safety.first_violation is not None:
            ex["first_violation"] = round(self.safety.first_violation, 6)
        if self.safety.first_collision is not None:
            ex["first_collision"] = round(self.safety.first_collision, 6)
        ex["violation_pairs"] = sorted("-".join(p) for p in self.safety.violation_pairs)
        ex["collision_pairs"] = sorted("-".join(p) for p in self.safety.collision_pairs)
        ex["uncounted"] = self.safety.uncounted_summary()
        if extra:
            ex.update(extra)
        return build_summary(scenario=sc.name, mode=mode, duration=self.t, n_a=len(a),
                             n_b=len(self.b_idx), safety=self.safety.summary(),
                             arrivals=self.arrivals, per_agent=per_agent, messages=messages,
                             runtime=runtime, extra=ex)

    def write_outputs(self, out_dir: str | Path, summary: dict[str, Any],
                      plots: bool = True) -> Path:
        """summary.json, trajectory.npz/.csv, scenario.toml-equivalent JSON and the plots."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        traj = self.recorder.finish()
        save_trajectory(traj, out / "trajectory.npz")
        save_trajectory_csv(traj, out / "trajectory.csv")
        write_summary(out / "summary.json", summary)
        write_summary(out / "scenario.json", self.scenario.to_dict())
        if plots:
            from world.plots import plot_min_distance, plot_trajectories

            p = self.scenario.params
            title = f"{self.scenario.name} ({summary['mode']})"
            plot_trajectories(traj, out / "trajectories.png", obstacles=self.obstacles,
                              rho=p.rho, title=title,
                              not_home=[r["id"] for r in summary.get("not_converged", ())])
            plot_min_distance(traj, out / "min_distance.png", d_m=p.d_m, rho=p.rho, title=title)
        return out
