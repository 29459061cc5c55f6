"""The objective: the multi-task H2 distance and its gradient (Section 3)."""
