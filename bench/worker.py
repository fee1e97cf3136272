"""One measurement in a fresh interpreter: ``python -m bench.worker '<json spec>'``.

A fresh process per scenario keeps the peak RSS (``ru_maxrss`` is a high-water
mark of the whole process) and the caches of one run out of the next. Prints
one JSON object on stdout.

Spec keys: ``impl`` ("sim" for ``world.sim.simulate`` or "numpy" for the
baseline), ``repeat``, and the scenario keys of ``bench.scenarios.build``.
"""

from __future__ import annotations

import json
import resource
import sys
import time


def _rss_kib() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux


def main(argv: list[str]) -> int:
    spec = json.loads(argv[0])
    from bench.scenarios import build

    sc, gen, gen_s = build(spec)
    impl = spec.get("impl", "sim")
    if impl == "sim":
        from world.sim import simulate
    else:
        from bench.numpy_baseline import simulate_numpy
    rss_before = _rss_kib()
    walls = []
    out: dict = {}
    for _ in range(spec.get("repeat", 1)):
        t0 = time.perf_counter()
        if impl == "sim":
            s = simulate(sc).summary
            wall = time.perf_counter() - t0
            out = {"control_steps": s["runtime"]["control_steps"],
                   "min_distance": {"AA": s["min_distance"]["AA"],
                                    "AB": s["min_distance"]["AB"]},
                   "converged": s["converged"], "n_a": s["agents"]["A"],
                   "violations": s["violations"], "collisions": s["collisions"]}
        else:
            r = simulate_numpy(sc)
            wall = time.perf_counter() - t0
            out = {k: r[k] for k in ("control_steps", "min_distance", "converged", "n_a")}
        walls.append(wall)
    out.update({"impl": impl, "walls": walls, "generator": gen, "gen_s": gen_s,
                "rss_before_kib": rss_before, "rss_peak_kib": _rss_kib(),
                "n_bodies": len(sc.agents), "duration": sc.sim.duration,
                "control_period": sc.sim.control_period})
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
