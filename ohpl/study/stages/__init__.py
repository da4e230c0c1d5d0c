"""The study's stages, one module each: every module that defines ``STAGE`` (``ohpl.study.stage.Stage``)
is a stage, run in the order of its notebook's name."""
