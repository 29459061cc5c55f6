"""The model: targets and plants, the network, its loops (paper Section 2)."""
