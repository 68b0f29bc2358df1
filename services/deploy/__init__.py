"""Deployment: one service per process, its configuration file, the launcher, the router, access control."""

__all__: list[str] = []
