"""Deployment: compose files, Zenoh configs, images, and a tiny Python router."""
