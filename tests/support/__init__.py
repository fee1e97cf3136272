"""Helpers shared by the test layers (scenario generators, process utilities)."""
