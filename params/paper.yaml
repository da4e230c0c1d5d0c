# The paper's protocol (Sections IV-V, Tables I-II, Figs 3-7):
#   ohpl study --params params/paper.yaml
# 8 YCB objects (export OHPL_YCB_DIR), 80 OHPL agents (8 objects x base/full x 5 seeds) and 48
# Scratch agents (x 3 seeds, 1000 episodes each), the corruption study with 10 trials per test
# image, 27 static runs (3 lights x 9 starts) and 81 moving runs (x 3 trials) per agent, the sweeps.
# Resumable stage by stage and model by model: re-run the same command after an interruption.
# A value not set here is the stage notebook's default (the paper's setting).
preset: paper
publish: true  # copies the run's figures and tables into figures/ at the repo root
run_dir: results/paper  # tracked by git: a run across sessions goes on from what was committed

objects: [baseball, cup-H, cup-J, rubiks, apple, mug, can, cracker]
start_box: any  # the committed run's proxy start boxes, about 6 oracle steps away (params/paper_far.yaml: 7-15)
seeds: [0, 1, 2, 3, 4]  # five OHPL agents per object and arch
scratch_seeds: [0, 1, 2]  # three Scratch agents per object and arch

stages:
  train:
    workers: 2  # two agents at once, one thread each
  corruption:
    workers: 2
  scratch:
    workers: 2  # two agents at once, one thread each: 1.43-1.49x the throughput of one (REPRODUCTION.md)
  static_reach:
    workers: 2  # two models at once, one thread each
  moving_reach:
    workers: 2
  sweeps:  # success against start offset (static) and object speed (moving), every model over its seeds;
    # Scratch is evaluated as trained (offset 0.08 m, speed 0.01), not retrained per value; 216 runs per model and value
    offsets: [0.04, 0.06, 0.08, 0.10, 0.12]  # m; 0.12 is the largest the robots reach (scene.MAX_START_OFFSET)
    speeds: [0.0, 0.01, 0.02, 0.03, 0.04]  # m per step per axis: static-floating, then the default up to 4x
    workers: 2
