"""The secure profile: mutual TLS, user/password authentication and a
default-deny access-control list on the router, for fleets whose world and
agents connect as Zenoh clients (docs/secure.md).

- ``deploy.secure.certs``: a throw-away CA and every certificate (openssl CLI).
- ``deploy.secure.profile``: the router and client JSON5 configs for a scenario.
"""

WORLD_ID = "world.zfleet"  # CN and username of the world process
ROUTER_ID = "router.zfleet"  # CN of the router's server certificate
# Both contain a dot, which agent ids ([a-z0-9_-]+) cannot: no agent can ever be
# issued the world's identity by accident.
