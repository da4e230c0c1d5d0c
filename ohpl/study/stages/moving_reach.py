"""Stage moving_reach (notebook 06, paper Table II): every model reaching a floating object
(``ohpl.study.reach``), then the claims table, which reads both reach stages. Its jobs may start
beside Scratch's training and the static stage: each waits for its agent."""

from ohpl.study import reach
from ohpl.study.stage import Stage

STAGE = Stage("moving_reach", "06_moving_reach", reads=("train", "scratch", "static_reach"),
              beside=("scratch", "static_reach"), check=reach.check)
