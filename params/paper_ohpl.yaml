# The paper run's OHPL models alone (reach and sweeps over every OHPL seed), in the paper run's
# folder, for their results before the Scratch agents finish training:
#   ohpl study --params params/paper_ohpl.yaml --stages capture train corruption static_reach moving_reach sweeps
# Every model's runs are cached per model, so the full run (params/paper.yaml) reuses them.
extends: paper.yaml
publish: false  # figures/ are published by the full run

stages:
  static_reach:
    methods: [ohpl]
  moving_reach:
    methods: [ohpl]
  sweeps:
    methods: [ohpl]
