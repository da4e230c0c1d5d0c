"""The study's numbers and pictures: statistics over agents, Tables I and II with the paper's
values, the computed claims, and the figures."""
