"""Shared pieces of passive-teleop: configuration, errors, wire protocol, transport helpers."""

__version__ = "0.1.0"
SCHEMA_VERSION = 1
"""Wire schema version carried in every message envelope (field ``v``)."""
