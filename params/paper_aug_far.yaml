# OHPL-aug at the paper's proxy distance, pre-registered in docs/OPERATING_POINT_PREREGISTRATION.md:
# params/paper_aug.yaml (seeds 100-102) with the far start boxes, into its own folder:
#   ohpl study --params params/paper_aug_far.yaml --stages capture train static_reach moving_reach sweeps
# Its comparators are the OHPL-full and Scratch agents of results/paper_far.
extends: paper_aug.yaml
run_dir: results/paper_aug_far
start_box: far
