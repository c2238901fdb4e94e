"""Scenario building and the synchronous multi-agent loop (no I/O)."""
