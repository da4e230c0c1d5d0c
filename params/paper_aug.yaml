# OHPL-aug's pre-registered run (docs/OHPL_AUG_PREREGISTRATION.md): the paper preset's grids,
# the full network trained with augmentation (arch aug), on the pre-registered seeds 100-102:
#   ohpl study --params params/paper_aug.yaml --stages capture train static_reach moving_reach sweeps
# Its comparator is OHPL-full of the paper run (results/paper, seeds 0-4).
preset: paper
publish: false  # the paper run's figures/ stay those of params/paper.yaml
run_dir: results/paper_aug

objects: [baseball, cup-H, cup-J, rubiks, apple, mug, can, cracker]
archs: [aug]
start_box: any  # the committed run's proxy start boxes (params/paper_aug_far.yaml: the far ones)
seeds: [100, 101, 102]  # pre-registered: never used before this run

stages:
  train:
    augment: {}  # ohpl.proxy.augment.DEFAULTS (ohpl-augment/1), as pre-registered
    workers: 2
  static_reach:
    methods: [ohpl]
    workers: 2
  moving_reach:
    methods: [ohpl]
    workers: 2
  sweeps:
    methods: [ohpl]
    offsets: [0.04, 0.06, 0.08, 0.10, 0.12]
    speeds: [0.0, 0.01, 0.02, 0.03, 0.04]
    workers: 2
