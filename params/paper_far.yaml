# The paper's protocol at the paper's proxy distance, pre-registered in
# docs/OPERATING_POINT_PREREGISTRATION.md: params/paper.yaml with the far start boxes (7-15 oracle
# steps from the goal, Sec. III-D), OHPL seeds 0-4 and Scratch seeds 0-2, into its own folder:
#   ohpl study --params params/paper_far.yaml
extends: paper.yaml
publish: false  # figures/ stay the committed run's until this one is complete
run_dir: results/paper_far
start_box: far
