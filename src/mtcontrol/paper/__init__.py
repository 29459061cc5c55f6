"""The paper's examples: plants, demo, experiments and figures.

The paper's examples: its benchmark plants and the demo of its Figure 2, the
random-target experiments of Figures 3-5, and paper-style figures.
"""
