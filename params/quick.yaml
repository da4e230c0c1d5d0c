# Quick smoke run of every stage of the study on whatever assets are present:
#   ohpl study --params params/quick.yaml
# Every figure is labelled "QUICK SMOKE RUN — not paper scale". The reach tables keep the 9 starts,
# under one light (of 3) with 1 trial. Budget: at most 15 minutes on a 2-core machine.
preset: quick
publish: false  # never overwrites the committed figures/
run_dir: runs/quick
# A value not set here is the stage notebook's default (the paper's setting).

# shared by every stage that declares them
objects: 1  # the first available object (YCB baseball with OHPL_YCB_DIR set, else pybullet_data's duck)
seeds: [0, 1]  # two agents per object and arch: intervals over agents need more than one

stages:
  capture:
    fig7_objects: 1
  train:
    episodes: 60
    train_config: {batch_size: 16}  # the full arch's update is the stage's cost: half the paper's batch
    eval_trials: 20
    workers: 2  # two agents at once, one thread each
  corruption:
    trials: 1
    workers: 2
  scratch:
    episodes: 4
    random_steps: 100
    scratch_config: {learning_starts: 100, checkpoint_every: 2}
    workers: 2
  static_reach:
    lights: [left]  # the robot's runs are about half the preset's time: one light of three
    workers: 2  # two models at once, one thread each
  moving_reach:
    trials: 1
    lights: [left]
    workers: 2
  sweeps:  # smoke scale: two values of each sweep, short episodes
    offsets: [0.04, 0.12]
    speeds: [0.0, 0.04]
    lights: [left]
    t_max: 10
    workers: 2
