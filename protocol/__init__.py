"""Pure protocol code: Panagou's vector fields, speed and steering laws, the
per-agent decision function, scenarios, and the wire format.

Nothing in this package performs network I/O or imports Zenoh; the agent
process, the world process and the in-process simulator all call into it.
"""
