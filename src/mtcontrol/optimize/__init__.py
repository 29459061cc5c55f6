"""Batched optimizers for any ``evaluate(X) -> (costs, grads)``."""
