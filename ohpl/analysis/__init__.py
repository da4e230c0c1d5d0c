"""The study's numbers and pictures: statistics over agents, the paper's published numbers, Tables I
and II beside them, the computed claims, the figures, and what the analysis commands (``ohpl
claims``, ``numbers``, ``spread``, ``recheck``, ``first-actions``) recompute from committed runs."""
