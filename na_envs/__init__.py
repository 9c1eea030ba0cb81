"""Registered Gymnasium environments of na-control (placeholder; the env helper fills this in)."""
