"""Fitting the network: open and closed loop, adaptation, starts, budgets, results."""
