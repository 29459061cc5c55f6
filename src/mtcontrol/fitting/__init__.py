"""Fitting the network: open and closed loop, adaptation, results."""
