"""Small scenario files shared by the process-level tests (e2e, netns)."""

from __future__ import annotations


def four_way(name: str, duration: float) -> str:
    """Four class-A agents swapping places across the origin while a class-B
    drives diagonally through the middle, as TOML text."""
    return f'''
name = "{name}"
[sim]
duration = {duration}
control_period = 0.05
[[agents]]
id = "a01"
class = "A"
start = [-3.0, 0.1, 0.0]
goal = [3.0, 0.0]
[[agents]]
id = "a02"
class = "A"
start = [3.0, -0.1, 3.1416]
goal = [-3.0, 0.0]
[[agents]]
id = "a03"
class = "A"
start = [0.1, -3.0, 1.5708]
goal = [0.0, 3.0]
[[agents]]
id = "a04"
class = "A"
start = [-0.1, 3.0, -1.5708]
goal = [0.0, -3.0]
[[agents]]
id = "b01"
class = "B"
start = [-4.0, -4.0, 0.7854]
speed = 0.3
'''
