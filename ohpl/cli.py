"""The ``ohpl`` command line. Bad input exits 2 with one line; long work shows a progress bar.

A command imports what it runs when it runs (each such import says "deferred"): ``main`` sets the
OpenMP wait policy before anything imports PyTorch, which reads it once."""

from __future__ import annotations

import argparse
import importlib.util
import json
import pkgutil
import sys
import warnings
from dataclasses import replace
from functools import partial
from pathlib import Path

from ohpl import threads
from ohpl.proxy.defaults import (AUGMENTED_ARCHS, AUGMENTS, BATCH_AUGMENTS, CHECKPOINT_EVERY, DEFAULT_START_BOX,
                                 EPISODES, OHPL_AUGMENT, START_BOXES)

DEVICES = ("auto", "cpu", "cuda")
ARCHS = ("base", "full", *AUGMENTED_ARCHS)  # aug, drq, svea: full, trained with that --augment
SWEEPS = ("offset", "speed")  # ohpl.analysis.sweep_curves.SWEEPS' names, without importing it here (a test checks)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line, no usage dump
        raise SystemExit(_fail(f"{self.prog}: {message}"))


class _Formatter(argparse.HelpFormatter):
    """Descriptions wrapped; an epilog of examples kept line by line, so each stays one command."""

    def _fill_text(self, text, width, indent):
        if text.startswith("example"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


# Each subcommand's description and one example (``ohpl COMMAND --help``); a test runs every example's parse.
COMMANDS = {
    "train": ("Train a DQN agent on the single-image localisation task: it learns to shift and zoom a square "
              "region of interest over one RGB image until it overlaps the target box (J > 0.8). Writes the agent "
              "file and its history (CSV; --log-dir adds TensorBoard logs), checkpoints as it goes and resumes "
              "with --resume.",
              "ohpl train --image my_view.png --box 120,120,120 --arch full --out agent.pt"),
    "localise": ("Run an agent, or the oracle or random policy, on the localisation task from seeded start boxes: "
                 "success at each overlap threshold J and the mean steps to J > 0.8; --gif draws an episode.",
                 "ohpl localise --agent agent.pt --image my_view.png --box 120,120,120 --trials 100 --gif episode.gif"),
    "bench": ("Performance figures: env steps, the DQN update, acting, rendering and a robot step (medians of "
              "interleaved rounds: compare ratios within one run).",
              "ohpl bench --json --no-robot"),
    "capture": ("Capture an object in the robot workspace: the single image I from the M start, its target box "
                "(the goal view projected through the intrinsics) and the test images of 9 starts x 3 lights.",
                "ohpl capture --object mug --out runs/mug"),
    "reach": ("Deploy an agent zero-shot in the simulated robot workspace: the policy moves the hand-eye camera "
              "until the gripper is in the target area in front of the object, static or moving.",
              "ohpl reach --agent mug.pt --object mug --start BL --light right --trials 3 --gif reach.gif"),
    "fetch-ycb": (None, "ohpl fetch-ycb --dest data/ycb --objects mug apple"),
    "export": ("Write an agent's Q-network as ONNX (the dynamic filter included, as plain ONNX ops) for robot "
               "stacks that load it: input state uint8 (N, 84, 84, 3), output q_values (N, 7); compared with "
               "PyTorch on 100 states. Needs the onnx extra: pip install -e '.[onnx]'.",
               "ohpl export --agent agent.pt --onnx policy.onnx"),
    "study": ("Run the study's notebooks (01_capture ... 07_sweeps) in order with papermill into one run folder; "
              "a stage whose parameters, notebook code and package code are unchanged is skipped.",
              "ohpl study --params params/quick.yaml"),
    "claims": ("The paper's claims, Tables I and II over agents and the sweep curves of one or more run folders "
               "read together (the models of several runs side by side): claims, table1/2_over_agents (.csv, .md), "
               "tables/sweep_* where the runs have sweeps, and their figures. Trains and simulates nothing.",
               "ohpl claims --runs results/paper results/paper_aug --out results/claims_with_aug"),
    "numbers": ("Print the figures of a paper-preset run that REPRODUCTION.md quotes: the proxy agents and the "
                "filter's parameter share, Tables I and II as mean success over agents, the Scratch learning "
                "curves, the corruption study and the stage wall times. Trains and simulates nothing.",
                "ohpl numbers --run results/paper_seed0"),
    "spread": ("The seed spread of the OHPL agents: write (or with --check, compare with) the summary of one row "
               "per agent and task, and print its pooled, per-seed, paired and per-start figures and, with "
               "--first-actions, the first-action figures.",
               "ohpl spread --runs results/paper_seed0 results/seed_spread --summary results/seed_spread/summary.csv "
               "--check --first-actions results/seed_spread/first_actions.csv"),
    "recheck": ("Recompute one sweep job (27 runs) of every seed-0 agent file of a run with this checkout's code "
                "and compare runs and cache keys with the committed ones; writes one row a job to "
                "OUT/<sweep>_<value>_<blas>.csv and exits 1 when any job differs.",
                "ohpl recheck --run results/paper --sweep offset --value 0.12 --out results/recheck"),
    "first-actions": ("The first greedy action of every OHPL agent of the runs' moving reach at each of the 9 "
                      "starts on the static view, the moving view and the moving view with the platform pasted "
                      "in; writes first_actions.csv and summary.csv and prints the checks of "
                      "results/first_actions/PREDICTIONS.md and the platform's pixels per object. Needs "
                      "OHPL_YCB_DIR and the agents' weights.",
                      "ohpl first-actions --runs results/paper results/paper_aug --out results/first_actions"),
}


def _document(sub) -> None:
    for name, parser in sub.choices.items():
        description, example = COMMANDS.get(name, (None, None))
        parser.description = parser.description or description
        parser.formatter_class = _Formatter
        if example:
            parser.epilog = f"example:\n  {example}"


def _fail(message: str) -> int:
    print(f"ohpl: error: {message}", file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    from ohpl.robot.fetch_ycb import add_command as add_fetch_ycb  # deferred
    from ohpl.robot.cli import add_commands as add_robot_commands  # deferred

    parser = _Parser(prog="ohpl", description="OHPL: One-shot Hand-eye Policy Learner: train a DQN to localise an "
                     "object in one hand-eye image, then reach it with a simulated arm.", formatter_class=_Formatter,
                     epilog="example (a committed agent, under a minute):\n  ohpl localise --agent "
                     "results/paper/train/mug_full_s0.pt --image results/paper/capture/mug/image.png --box "
                     "results/paper/capture/mug/target.json --gif mug.gif\nmore: ohpl COMMAND --help")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    add_train_command(sub)
    add_localise_command(sub)
    add_bench_command(sub)
    add_export_command(sub)
    add_robot_commands(sub)
    add_fetch_ycb(sub)
    add_study_command(sub)
    add_analysis_commands(sub)
    for name in ("train", "localise", "bench", "reach", "recheck", "first-actions"):
        add_threads_option(sub.choices[name])
    add_device_option(sub.choices["reach"])
    _document(sub)
    return parser


def add_train_command(sub) -> None:
    tr = sub.add_parser("train", help="train a DQN on the single-image localisation task")
    tr.add_argument("--image", required=True, help="RGB image file (I)")
    tr.add_argument("--box", required=True, help="target box 'x,y,w' or a target.json")
    tr.add_argument("--arch", default="full", choices=ARCHS,
                    help="base (plain DQN), full (with the dynamic filter; the default), or aug, drq, svea: full "
                         "trained with --augment ohpl, drq or svea")
    tr.add_argument("--episodes", type=int, default=None, help=f"training episodes (default {EPISODES})")
    tr.add_argument("--seed", type=int, default=0, help="seed of the network, exploration and episodes (default 0)")
    tr.add_argument("--margin", type=int, default=None,
                    help="pixels the RoI may leave the image, mirrored there (default 60; 0: the paper's proxy)")
    add_start_box_option(tr, "training's")
    tr.add_argument("--checkpoint-every", type=int, default=None,
                    help=f"episodes between checkpoints (default {CHECKPOINT_EVERY})")
    tr.add_argument("--out", required=True, help="agent file to write (agent.pt)")
    tr.add_argument("--resume", action="store_true", help="go on from the last checkpoint (--out's .partial.pt)")
    tr.add_argument("--log-dir", default=None,
                    help="also write TensorBoard event files there (return, success, loss, epsilon, learning rate)")
    tr.add_argument("--augment", nargs="?", const=OHPL_AUGMENT, default=None, choices=AUGMENTS,
                    help="ohpl (the default with no name: OHPL-aug, the surround of the box in I painted over, "
                         "ohpl.proxy.augment), drq (random shift of every sampled batch) or svea (random overlay, "
                         "targets on the clean states) (ohpl.proxy.batch_augment)")
    add_device_option(tr)
    tr.set_defaults(func=run_train)


def add_start_box_option(parser, whose: str) -> None:
    parser.add_argument("--start-box", default=DEFAULT_START_BOX, choices=START_BOXES,
                        help=f"the {whose} start boxes: far (7-15 oracle steps from the goal, the paper's "
                             f"Sec. III-D) or any (every box containing the target, about 6; default {DEFAULT_START_BOX})")


def add_localise_command(sub) -> None:
    lo = sub.add_parser("localise", help="evaluate a policy on the localisation task")
    who = lo.add_mutually_exclusive_group(required=True)
    who.add_argument("--agent", help="agent file")
    who.add_argument("--policy", help="reference policy: oracle or random")
    lo.add_argument("--image", required=True, help="RGB image file (I)")
    lo.add_argument("--box", required=True, help="target box 'x,y,w' or a target.json")
    lo.add_argument("--trials", type=int, default=100, help="seeded start boxes (default 100)")
    lo.add_argument("--seed", type=int, default=0, help="seed of the start boxes and the steps (default 0)")
    add_start_box_option(lo, "evaluation's")
    lo.add_argument("--json", action="store_true", help="print one JSON object")
    lo.add_argument("--gif", default=None, help="write the first episode as a GIF (boxes, step, J, action)")
    lo.add_argument("--full-episode", action="store_true",
                    help="the GIF runs all T_max steps instead of stopping at success")
    lo.set_defaults(func=run_localise)


def add_bench_command(sub) -> None:
    be = sub.add_parser("bench", help="measure performance figures")
    be.add_argument("--json", action="store_true", help="print one JSON object")
    be.add_argument("--no-robot", action="store_true", help="skip the robot workspace figures")
    be.add_argument("--beside-load", action="store_true",
                    help="also time the update and a reach episode beside a busy process holding one core")
    be.add_argument("--parts", action="store_true", help="also time one Scratch step part by part, and its levers, and the field's "
                                                          "baselines' update (drq, svea) beside OHPL-full's")
    be.add_argument("--peer", default=None, help="sb3: also train stable-baselines3's DQN beside ohpl's on the "
                    "same env and budget")
    be.add_argument("--peer-episodes", type=int, default=200,
                    help="training episodes for --peer (each trainer; default 200)")
    be.set_defaults(func=run_bench)


def add_export_command(sub) -> None:
    ex = sub.add_parser("export", help="write an agent's Q-network as ONNX for a robot stack")
    ex.add_argument("--agent", required=True, help="agent file (agent.pt)")
    ex.add_argument("--onnx", required=True, help="ONNX file to write (policy.onnx)")
    ex.add_argument("--no-check", action="store_true",
                    help="skip the comparison with PyTorch on 100 states (it needs onnxruntime)")
    ex.set_defaults(func=run_export)


def add_threads_option(parser) -> None:
    parser.add_argument("--threads", type=int, default=None,
                        help="threads for PyTorch, OpenCV and llvmpipe (default: $OHPL_THREADS, else 1)")


def add_device_option(parser) -> None:
    parser.add_argument("--device", choices=DEVICES, default="cpu",
                        help="where the network runs (auto: cuda when available; default cpu)")


def run_train(args) -> int:
    from ohpl.proxy.agent import DQNConfig, load_agent, train  # deferred
    from ohpl.proxy.env import TRAIN_MARGIN  # deferred
    from ohpl.proxy.images import check_box, load_image, parse_box  # deferred
    from ohpl.provenance.manifest import check_writable_dir  # deferred
    from ohpl.proxy.network import parameter_counts  # deferred
    from ohpl.provenance.runlock import agent_lock_path, file_lock  # deferred

    image = load_image(args.image)
    box = check_box(parse_box(args.box), image.shape)
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder: give the agent file to write (e.g. {out / 'agent.pt'})")
    check_writable_dir(out.parent, "--out folder")
    augment = AUGMENTED_ARCHS.get(args.arch, args.augment)
    if args.augment is not None and args.augment != augment:
        raise ValueError(f"--arch {args.arch} trains with --augment {augment}, not {args.augment}")
    config = DQNConfig(arch="full" if args.arch in AUGMENTED_ARCHS else args.arch, seed=args.seed,
                       start_box=args.start_box, batch_augment=augment if augment in BATCH_AUGMENTS else None)
    if args.episodes is not None:
        config = replace(config, episodes=args.episodes)
    if args.checkpoint_every is not None:
        config = replace(config, checkpoint_every=args.checkpoint_every)
    DQNConfig(**vars(config))  # re-validate after replace
    margin = TRAIN_MARGIN if args.margin is None else args.margin
    metadata = {"image": str(args.image), **box_object(args.box)}
    with file_lock(agent_lock_path(out), f"--out {out}", "another ohpl train"):  # one writer per agent file
        train(image, box, config, args.out, resume=args.resume, extra_metadata=metadata, margin=margin,
              device=args.device, augment=True if augment == OHPL_AUGMENT else None, log_dir=args.log_dir)
        agent = load_agent(args.out)
    done, share = agent.metadata["progress"], parameter_counts(agent.net)
    print(f"wrote {args.out}: {config.arch}, {done['episode']} episodes, {done['step']} steps; "
          f"{share['total']:,} parameters, dynamic filter {share['filter']} ({100 * share['filter_share']:.3f} %)")
    return 0


def box_object(box: str) -> dict:
    """``{"object": record}`` when ``box`` is a capture's target.json (``ohpl capture``), which
    names its object (``ohpl.robot.objects.object_record``): the agent records what it was trained on."""
    if Path(box).suffix != ".json":
        return {}
    record = json.loads(Path(box).read_text()).get("object")
    return {"object": record} if isinstance(record, dict) and {"set", "name", "sha256"} <= set(record) else {}


def run_localise(args) -> int:
    from ohpl.proxy.agent import load_agent  # deferred
    from ohpl.proxy.env import LocalisationEnv  # deferred
    from ohpl.proxy.evaluate import localise, make_policy, start_boxes  # deferred
    from ohpl.proxy.images import check_box, load_image, parse_box  # deferred
    from ohpl.proxy.viz import check_gif_path  # deferred

    image = load_image(args.image)
    box = check_box(parse_box(args.box), image.shape)
    if args.gif:
        check_gif_path(args.gif)
    policy = load_agent(args.agent) if args.agent else args.policy
    if args.policy is not None:
        make_policy(args.policy, LocalisationEnv(image, box), args.seed)  # validates the name
    result = localise(policy, image, box, trials=args.trials, seed=args.seed, start_box=args.start_box)
    result["policy"] = args.agent or args.policy
    if args.gif:
        from ohpl.proxy.viz import localisation_gif_frames, save_gif  # deferred

        env = LocalisationEnv(image, box, terminate_on_success=False)
        pol = policy if not isinstance(policy, str) else make_policy(policy, env, args.seed)
        save_gif(args.gif, localisation_gif_frames(env, pol, start_boxes(image.shape, box, 1, args.seed, args.start_box)[0], args.seed,
                                                   args.full_episode))
        result["gif"] = args.gif
    if args.json:
        print(json.dumps(result))
    else:
        s = result["success"]
        print(f"{result['policy']}: " + ", ".join(f"J>{t}: {100 * v['success']:.1f}% (SE {100 * v['se']:.1f})"
                                              for t, v in s.items()))
        steps = result["mean_steps_to_success"]
        print(f"mean steps to J>0.8: {'none succeeded' if steps is None else f'{steps:.1f}'}, "
              f"trials {result['trials']}")
    return 0


def run_export(args) -> int:
    from ohpl.proxy.export import export_onnx, parity  # deferred

    if not Path(args.agent).is_file():
        raise ValueError(f"agent file not found: {args.agent}")
    res = export_onnx(args.agent, args.onnx)
    check = ("not compared" if args.no_check
             else f"max |ONNX - PyTorch| {parity(args.agent, args.onnx):.1e} on 100 states")
    print(f"wrote {res['onnx']}: arch {res['arch']}, opset {res['opset']}, input {res['input']}, output "
          f"{res['output']} (argmax: the action); {check}")
    return 0


def run_bench(args) -> int:
    from ohpl.bench import bench  # deferred

    if args.peer is not None:
        from ohpl.proxy.peer import check_peer  # deferred

        if args.peer_episodes < 1:
            raise ValueError(f"--peer-episodes must be a positive integer, got {args.peer_episodes}")
        check_peer(args.peer)  # before the other figures: a missing library costs nothing
    result = bench(robot=not args.no_robot, beside=args.beside_load, parts=args.parts, peer=args.peer,
                   peer_episodes=args.peer_episodes)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


def _stage_names() -> list[str]:
    """The stages, named by their modules in ohpl/study/stages/, found without importing them (so
    that ``--help`` loads no PyTorch)."""
    folder = importlib.util.find_spec("ohpl.study.stages").submodule_search_locations
    return sorted(m.name for m in pkgutil.iter_modules(folder))


def add_study_command(sub) -> None:
    st = sub.add_parser("study", help="run the study's notebooks in order with papermill")
    st.add_argument("--params", required=True, help="YAML parameters (params/quick.yaml, params/paper.yaml)")
    st.add_argument("--stages", nargs="+", default=None, help=f"stages to run (default all, in their notebooks' order): {', '.join(_stage_names())}")
    st.add_argument("--out", default=None, help="run folder (default: the params' run_dir, else runs/<preset>)")
    st.add_argument("--address", default=None, help="join the Ray cluster at HOST:PORT (default: the params' "
                                                     "ray.address, else Ray starts here with `workers` slots)")
    st.add_argument("--force", action="store_true", help="run the stages even when their outputs are complete")
    st.add_argument("--allow-code", action="store_true",
                    help="run the code that parameters such as scratch_impl name (refused without it)")
    st.set_defaults(func=run_study_command)


def run_study_command(args) -> int:
    from ohpl.study.runner import StageFailed, run_study  # deferred

    try:
        report = run_study(args.params, args.stages, args.out, force=args.force, address=args.address,
                           allow_code=args.allow_code)
    except StageFailed as err:
        print(f"ohpl: error: {err}", file=sys.stderr)
        return 1
    total = sum(r["wall_s"] for r in report.values())
    print(f"study finished: {len(report)} stages, {total:.0f} s")
    return 0


def add_analysis_commands(sub) -> None:
    """The commands that recompute a run's tables and figures from its committed files."""
    cl = sub.add_parser("claims", help="the claims and Tables I-II over agents of run folders read together")
    cl.add_argument("--runs", nargs="+", required=True, help="run folders (or flat seed-spread folders) to read")
    cl.add_argument("--out", required=True, help="folder for the tables and figures")
    cl.add_argument("--no-figures", action="store_true", help="write the tables only")
    cl.set_defaults(func=run_claims)
    nu = sub.add_parser("numbers", help="print the figures REPRODUCTION.md quotes for a paper-preset run")
    nu.add_argument("--run", required=True, help="a paper-preset run folder (results/paper)")
    nu.set_defaults(func=run_numbers)
    sp = sub.add_parser("spread", help="the OHPL agents' seed spread: summary and figures")
    sp.add_argument("--runs", nargs="+", required=True, help="run folders (or flat seed-spread folders) to read")
    sp.add_argument("--summary", required=True, help="summary CSV to write (with --check: to compare with)")
    sp.add_argument("--check", action="store_true", help="compare with --summary instead of writing it (exit 1 "
                    "when it differs)")
    sp.add_argument("--first-actions", default=None, help="a first_actions.csv (ohpl first-actions) to report on")
    sp.set_defaults(func=run_spread)
    re_ = sub.add_parser("recheck", help="recompute a run's sweep jobs and compare them with the committed ones")
    re_.add_argument("--run", required=True, help="run folder with a sweeps stage (results/paper)")
    re_.add_argument("--sweep", choices=SWEEPS, default="offset", help="which sweep (default offset)")
    re_.add_argument("--value", type=float, default=0.12, help="the sweep's value (default 0.12)")
    re_.add_argument("--out", required=True, help="folder for <sweep>_<value>_<blas>.csv")
    re_.set_defaults(func=run_recheck)
    fa = sub.add_parser("first-actions", help="the OHPL agents' first greedy actions on three views")
    fa.add_argument("--runs", nargs="+", required=True, help="run folders whose OHPL agents to read")
    fa.add_argument("--out", required=True, help="folder for first_actions.csv and summary.csv")
    fa.set_defaults(func=run_first_actions)


def _folders(paths, flag: str) -> list[Path]:
    """``paths`` as folders, each of which must exist."""
    folders = [Path(p) for p in ([paths] if isinstance(paths, str) else paths)]
    missing = [str(p) for p in folders if not p.is_dir()]
    if missing:
        raise ValueError(f"{flag}: no such folder: {', '.join(missing)}")
    return folders


def run_claims(args) -> int:
    from ohpl.analysis.claims_report import write_claims_report  # deferred

    runs, paths = write_claims_report(_folders(args.runs, "--runs"), args.out, figures=not args.no_figures)
    counts = runs.groupby(["method", "arch"])["seed"].nunique()
    print(f"{len(runs)} episodes; seeds per model: {counts.to_dict()}; {len(paths)} files written to {args.out}")
    return 0


def run_numbers(args) -> int:
    from ohpl.analysis.run_numbers import run_numbers as numbers  # deferred

    print("\n".join(numbers(_folders(args.run, "--run")[0])))
    return 0


def run_spread(args) -> int:
    import pandas as pd  # deferred

    from ohpl.analysis import seed_spread  # deferred
    from ohpl.provenance.manifest import atomic_write  # deferred

    runs = seed_spread.spread_runs(_folders(args.runs, "--runs"))
    summary = seed_spread.summary(runs)
    actions = pd.read_csv(args.first_actions) if args.first_actions else None
    if args.check:
        committed = pd.read_csv(args.summary)
        if not seed_spread.same_summary(committed, summary):
            print(f"{args.summary} differs from the runs:")
            print(pd.concat([committed, summary]).drop_duplicates(keep=False).to_string())
            return 1
        print(f"{args.summary} reproduced exactly")
    else:
        atomic_write(args.summary, lambda tmp: summary.to_csv(tmp, index=False))
    print("\n".join(seed_spread.spread_lines(runs, summary, actions)))
    return 0


def recompute_sweep_job(scratch_run, model, sweep: str, value: float, key: dict) -> None:
    """One sweep job by the study's own code (``ohpl.study.stages.sweeps``), as its cache key says."""
    from ohpl.robot.deploy import ReachSpec  # deferred
    from ohpl.study.reach import Models  # deferred
    from ohpl.study.stages.sweeps import Sweep, sweep_runs  # deferred

    method, arch, obj, seed = model
    spec = ReachSpec(key["trials"], key["seed"], key["renderer"], key["robot_urdf"], key["t_max"])
    values = Sweep(offsets=(value,)) if sweep == "offset" else Sweep(speeds=(value,))
    sweep_runs(scratch_run, Models((obj,), (arch,), (method,), (seed,), (seed,)), values, spec)


def run_recheck(args) -> int:
    from tqdm import tqdm  # deferred

    from ohpl.analysis import recheck  # deferred
    from ohpl.provenance.manifest import atomic_write  # deferred

    run = _folders(args.run, "--run")[0]
    out = Path(args.out) / f"{args.sweep}_{args.value:g}_{recheck.blas_core().lower()}.csv"
    bar = partial(tqdm, desc=f"{args.sweep} {args.value:g}", unit="job")
    table = recheck.recheck(run, args.sweep, args.value, recompute_sweep_job, bar)
    atomic_write(out, lambda tmp: table.to_csv(tmp, index=False))
    same = int(table["same_file"].sum())
    print(table.to_string(index=False))
    print(f"{same} of {len(table)} jobs recomputed byte for byte; {int(table['runs_differing'].sum())} of "
          f"{int(table['runs'].sum())} runs differ ({out})")
    return 0 if same == len(table) else 1


def run_first_actions(args) -> int:
    from ohpl.analysis.first_actions import write_first_actions  # deferred

    paths, lines = write_first_actions(_folders(args.runs, "--runs"), args.out)
    print("\n".join(lines))
    print(f"wrote {', '.join(map(str, paths))}")
    return 0


def _one_line(message, category, filename, lineno, line=None) -> str:
    """A warning as the user reads it: its category and message on one line, no source line."""
    return f"{category.__name__}: {message}\n"


def main(argv=None) -> int:
    threads.set_wait_policy()  # before anything imports PyTorch: libgomp reads it once
    warnings.formatwarning = _one_line
    args = build_parser().parse_args(argv)
    try:
        if hasattr(args, "threads"):
            threads.apply(args.threads)
        else:
            threads.prepare_environment()
        if hasattr(args, "device"):
            from ohpl.proxy.agent import resolve_device  # deferred

            resolve_device(args.device)  # refuse an absent GPU before any work
        return args.func(args)
    except ValueError as err:
        return _fail(str(err))
    except OSError as err:  # a full disk, a folder gone: one line, no traceback
        return _fail(f"{err.filename + ': ' if err.filename else ''}{err.strerror or err}")
    except KeyboardInterrupt:
        print("ohpl: interrupted (training resumes from its last checkpoint with --resume)", file=sys.stderr)
        return 130
