"""Resumable parallel sweeps of fits: executors and the crash-safe store."""
