# The paper run's OHPL models alone (reach and sweeps over every OHPL seed), in the paper run's
# folder, for their results before the Scratch agents finish training:
#   ohpl study --params params/paper_ohpl.yaml --stages capture train corruption static_reach moving_reach sweeps
# Every model's runs are cached per model, so the full run (params/paper.yaml) reuses them.
preset: paper
publish: false  # figures/ are published by the full run
run_dir: results/paper  # tracked by git: a run across sessions goes on from what was committed

objects: [baseball, cup-H, cup-J, rubiks, apple, mug, can, cracker]
archs: [base, full]
seeds: [0, 1, 2, 3, 4]  # five OHPL agents per object and arch
scratch_seeds: [0, 1, 2]  # three Scratch agents per object and arch
renderer: auto

stages:
  capture:
    fig7_objects: 2
  train:
    episodes: 500
    eval_trials: 100
    augment: null  # the settings of arch "aug" agents (null: ohpl.augment.DEFAULTS); OHPL-aug's run: params/paper_aug.yaml
    workers: 2  # two agents at once, one thread each
  corruption:
    trials: 10
    blur_kernels: [7, 15]
    noise_variances: [10, 20]
    lights: [right, above]
    workers: 2
  scratch:
    episodes: 1000
    random_steps: 1000  # 1000 random steps first, then eps-greedy
    workers: 2  # two agents at once, one thread each: 1.43-1.49x the throughput of one (REPRODUCTION.md)
  static_reach:
    methods: [ohpl]
    trials: 1
    workers: 2  # two models at once, one thread each
  moving_reach:
    methods: [ohpl]
    trials: 3
    workers: 2
  sweeps:  # success against start offset (static) and object speed (moving), every model over its seeds
    methods: [ohpl]  # Scratch is evaluated as trained (offset 0.08 m, speed 0.01), not retrained per value
    offsets: [0.04, 0.06, 0.08, 0.10, 0.12]  # m; 0.12 is the largest the robots reach (scene.MAX_START_OFFSET)
    speeds: [0.0, 0.01, 0.02, 0.03, 0.04]  # m per step per axis: static-floating, then the default up to 4x
    trials: 1  # 216 runs per model and value (8 objects x 9 starts x 3 lights)
    workers: 2
