"""Bounds on the multi-task problem: Theorems 3, 4 and 5 (Section 4)."""
