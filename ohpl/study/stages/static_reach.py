"""Stage static_reach (notebook 05, paper Table I): every model reaching a static object
(``ohpl.study.reach``). Its jobs may start beside the training stages: each waits for its agent."""

from ohpl.study import reach
from ohpl.study.stage import Stage

STAGE = Stage("static_reach", "05_static_reach", reads=("train", "scratch"), beside=("train", "scratch"),
              check=reach.check)
