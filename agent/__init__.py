"""One class-A agent process: an asyncio loop over one Zenoh session that
computes its control only from what it has received (``agent.process``), and
the Zenoh plumbing it shares with the world process (``agent.net``)."""
