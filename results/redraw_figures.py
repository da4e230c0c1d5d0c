"""Fig. 4 and Fig. 5 of the committed paper run, drawn again from its data by today's plotting code
(``ohpl.report``), into results/paper_seed0/figures/ and the published figures/:

    OHPL_KERNEL_MARCH=legacy OHPL_YCB_DIR=... python results/redraw_figures.py

Fig. 5 reads the corruption runs (results/paper_seed0/corruption/*.csv); Fig. 4 rolls out the committed
baseball OHPL-full agent from the first evaluation start box, as notebook 02 does (the legacy
kernel build is the one that agent was trained with, so the rollout is the run's own).
"""

import shutil
from pathlib import Path

import pandas as pd

from ohpl import report, study
from ohpl.agent import load_agent
from ohpl.env import LocalisationEnv
from ohpl.evaluate import rollout, start_boxes

HERE = Path(__file__).resolve().parent
RUN = HERE / "paper_seed0"
OBJECTS = ["baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker"]
PANELS = {"Gaussian blur": ["original", "blur 7", "blur 15"], "Gaussian noise": ["original", "noise 10", "noise 20"],
          "Illumination": ["original", "light right", "light above"]}


def main() -> None:
    results = pd.concat([pd.read_csv(RUN / "corruption" / f"{o}.csv") for o in OBJECTS], ignore_index=True)
    paths = report.save_figure(report.corruption_figure(results, PANELS), RUN, "fig5_corruption", "paper", OBJECTS)
    cap = study.load_capture(RUN, OBJECTS[0])
    agent = load_agent(RUN / "train" / f"{OBJECTS[0]}_full.pt")
    env = LocalisationEnv(cap["image"], cap["box"], terminate_on_success=False, margin=0)
    run = rollout(env, agent, start_boxes(env.image.shape, env.target, 1, 0)[0], 0, keep_states=True)
    paths += report.save_figure(report.localisation_figure(cap["image"], run), RUN, "fig4_localisation", "paper",
                                OBJECTS)
    for path in paths:
        shutil.copy2(path, HERE.parent / "figures" / path.name)
    print("\n".join(map(str, paths)))


if __name__ == "__main__":
    main()
