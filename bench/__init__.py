"""Benchmarks of zfleet's hot paths, run with ``python -m bench`` (``make bench``).

Each benchmark returns a markdown section that ``bench.__main__`` writes into
``docs/benchmarks.md`` between its ``<!-- bench:NAME -->`` markers; everything
else in that file is left as it is.
"""
