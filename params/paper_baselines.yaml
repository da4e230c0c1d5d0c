# The field's augmentation baselines beside OHPL-aug (ohpl.proxy.batch_augment): DrQ's random shift
# (arch drq) and SVEA's random overlay with targets on clean states (arch svea), each the full
# network, trained on the same one image I and box in the same DQN, with the paper preset's grids:
#   ohpl study --params params/paper_baselines.yaml --stages capture train static_reach moving_reach sweeps
# Fresh seeds, fixed before any of these agents was trained. Its comparators are the OHPL-full,
# OHPL-aug and Scratch agents of the run it is read beside (ohpl claims --runs results/paper_far results/paper_baselines):
# read it beside a run made by the same code and start boxes.
preset: paper
publish: false  # the paper run's figures/ stay those of params/paper.yaml
run_dir: results/paper_baselines

objects: [baseball, cup-H, cup-J, rubiks, apple, mug, can, cracker]
archs: [drq, svea]
start_box: far  # as results/paper_far, the run it is read beside
seeds: [200, 201, 202]

stages:
  train:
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
