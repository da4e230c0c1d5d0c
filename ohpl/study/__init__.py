"""The study: its parameters files, the run folder and its agents, the stages' notebooks run by
papermill in order (or side by side), and the jobs they hand to Ray."""
