"""Small scenario files shared by the process-level tests (e2e, netns)."""

from __future__ import annotations


def _four_agents(ew: float, ns: float) -> str:
    """a01/a02 swapping places along x at ±``ew``, a03/a04 along y at ±``ns``."""
    return f'''
[[agents]]
id = "a01"
class = "A"
start = [-{ew}, 0.1, 0.0]
goal = [{ew}, 0.0]
[[agents]]
id = "a02"
class = "A"
start = [{ew}, -0.1, 3.1416]
goal = [-{ew}, 0.0]
[[agents]]
id = "a03"
class = "A"
start = [0.1, -{ns}, 1.5708]
goal = [0.0, {ns}]
[[agents]]
id = "a04"
class = "A"
start = [-0.1, {ns}, -1.5708]
goal = [0.0, -{ns}]'''


def four_way(name: str, duration: float, stagger: float = 0.0) -> str:
    """Four class-A agents swapping places across the origin while a class-B
    drives diagonally through the middle, as TOML text. ``stagger`` (m) moves
    the north-south pair's starts and goals that much further out, so that it
    reaches the centre after the east-west pair instead of with it."""
    return f'''
name = "{name}"
[sim]
duration = {duration}
control_period = 0.05{_four_agents(3.0, 3.0 + stagger)}
[[agents]]
id = "b01"
class = "B"
start = [-4.0, -4.0, 0.7854]
speed = 0.3
'''


def obstacle_four_way(name: str, duration: float) -> str:
    """Four class-A agents swapping places across an obstacle at the origin, with two
    more beside their paths, as TOML text: the plan (17) takes each round the middle
    one while its neighbours' nodes (19) push it along the others."""
    return f'''
name = "{name}"
[sim]
duration = {duration}
control_period = 0.05{_four_agents(4.0, 4.5)}
[[obstacles]]
center = [0.0, 0.0]
radius = 0.5
[[obstacles]]
center = [1.8, 1.7]
radius = 0.4
[[obstacles]]
center = [-1.7, -1.8]
radius = 0.4
'''


def dead_in_the_road(duration: float) -> str:
    """a01 starts on b01's road, a class-B driving east that reaches it at 16 s;
    a02 parks far off. Faults on a01 say whether b01 drives into a robot that still
    avoids."""
    return f'''
name = "dead-in-the-road"
[sim]
duration = {duration}
[[agents]]
id = "a01"
class = "A"
start = [0.0, 0.0, 1.5708]
goal = [0.0, 8.0]
[[agents]]
id = "a02"
class = "A"
start = [6.0, 6.0, 0.0]
goal = [9.0, 6.0]
[[agents]]
id = "b01"
class = "B"
start = [-8.0, 0.05, 0.0]
speed = 0.5
'''



def chased(duration: float = 14.0) -> str:
    """a01 drives east to (8, 0) with class-B b01 catching up behind it (0.6 m/s from
    1.5 m back): b01 comes into a01's view (R_c) at about 3 s. A fault on a01 then
    says what its robot does with a class-B in view (its contingency plan)."""
    return f'''
name = "chased"
[sim]
duration = {duration}
[[agents]]
id = "a01"
class = "A"
start = [0.0, 0.0, 0.0]
goal = [8.0, 0.0]
[[agents]]
id = "b01"
class = "B"
start = [-1.5, 0.0, 0.0]
speed = 0.6
'''
