"""First greedy action of every seed-spread agent (8 objects x 2 archs x seeds 0-2) at each start.

Three views per start (light left): the static view, the moving view (no platform) and the moving
view with the static view's platform pixels pasted in. Writes ``first_actions.csv`` and prints, per
agent, how many starts choose "zoom in" on each view beside its moving success (``summary.csv``).
Seed 0 is the paper run's agents (``results/paper_seed0/train``); seeds 1-2 are not committed: make them
into ``AGENTS`` with ``ohpl train --image results/paper_seed0/capture/OBJ/image.png --box
results/paper_seed0/capture/OBJ/target.json --arch ARCH --seed N --out AGENTS/OBJ_ARCH_sN.pt`` (one thread,
as ``manifest.json`` records). Run from the repository root with OHPL_YCB_DIR set.
"""
import pandas as pd
from ohpl.proxy.agent import load_agent
from ohpl.robot.env import ReachEnv
from ohpl.robot import scene as sc
from ohpl.proxy.images import to_state
from ohpl import ACTIONS
AGENTS = "runs/seed_spread"
names = [a for a, _ in ACTIONS]
OBJECTS = ["baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker"]
summ = pd.read_csv("results/seed_spread/summary.csv")
rows = []
for obj in OBJECTS:
    views = {}
    for mode in ("static", "moving"):
        e = ReachEnv(obj, mode)
        for s in sc.STARTS:
            e.reset(seed=0, options={"start": s}); img = e.render().copy(); _, seg = e.hand_eye_view(segmentation=True)
            views[mode, s] = (img, seg, e.scene.platform)
        e.close()
    for arch in ("base", "full"):
        for seed in (0, 1, 2):
            pt = f"results/paper_seed0/train/{obj}_{arch}.pt" if seed == 0 else f"{AGENTS}/{obj}_{arch}_s{seed}.pt"
            ag = load_agent(pt)
            for s in sc.STARTS:
                st, mv = views["static", s], views["moving", s]
                pasted = mv[0].copy(); plat = st[1] == st[2]; pasted[plat] = st[0][plat]
                rows.append({"object": obj, "arch": arch, "seed": seed, "start": s,
                             **{k: names[int(ag.q_values(to_state(im)).argmax())] for k, im in
                                (("static", st[0]), ("moving", mv[0]), ("moving_with_platform", pasted))}})
r = pd.DataFrame(rows)
r.to_csv("results/seed_spread/first_actions.csv", index=False)
g = r.groupby(["object", "arch", "seed"]).agg(moving_zoom_in=("moving", lambda x: (x == "zoom_in").sum()),
                                               static_zoom_in=("static", lambda x: (x == "zoom_in").sum()),
                                               pasted_zoom_in=("moving_with_platform", lambda x: (x == "zoom_in").sum())).reset_index()
m = summ[summ["mode"] == "moving"][["object", "arch", "seed", "success_pct"]]
g = g.merge(m, on=["object", "arch", "seed"])
print(g.to_string())
print(g[["moving_zoom_in", "success_pct"]].corr())
