"""The ``ohpl`` command line. Bad input exits 2 with one line; long work shows a progress bar."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line, no usage dump
        raise SystemExit(_fail(f"{self.prog}: {message}"))


def _fail(message: str) -> int:
    print(f"ohpl: error: {message}", file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    from ohpl.fetch_ycb import add_command as add_fetch_ycb
    from ohpl.robot.cli import add_commands as add_robot_commands
    from ohpl.study import add_command as add_study

    parser = _Parser(prog="ohpl", description="OHPL: One-shot Hand-eye Policy Learner")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    tr = sub.add_parser("train", help="train a DQN on the single-image localisation task")
    tr.add_argument("--image", required=True, help="RGB image file (I)")
    tr.add_argument("--box", required=True, help="target box 'x,y,w' or a target.json")
    tr.add_argument("--arch", default="full", help="base (plain DQN) or full (with the dynamic filter)")
    tr.add_argument("--episodes", type=int, default=None, help="training episodes (default: DQNConfig)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--margin", type=int, default=None,
                    help="pixels the RoI may leave the image, mirrored there (default 60; 0: the paper's proxy)")
    tr.add_argument("--checkpoint-every", type=int, default=None, help="episodes between checkpoints")
    tr.add_argument("--out", required=True, help="agent file to write (agent.pt)")
    tr.add_argument("--resume", action="store_true", help="go on from the last checkpoint (--out's .partial.pt)")
    tr.set_defaults(func=run_train)

    lo = sub.add_parser("localise", help="evaluate a policy on the localisation task")
    who = lo.add_mutually_exclusive_group(required=True)
    who.add_argument("--agent", help="agent file")
    who.add_argument("--policy", help="reference policy: oracle or random")
    lo.add_argument("--image", required=True)
    lo.add_argument("--box", required=True, help="target box 'x,y,w' or a target.json")
    lo.add_argument("--trials", type=int, default=100, help="seeded start boxes")
    lo.add_argument("--seed", type=int, default=0)
    lo.add_argument("--json", action="store_true", help="print one JSON object")
    lo.add_argument("--gif", default=None, help="write the first episode as a GIF")
    lo.set_defaults(func=run_localise)

    be = sub.add_parser("bench", help="measure performance figures")
    be.add_argument("--json", action="store_true", help="print one JSON object")
    be.add_argument("--no-robot", action="store_true", help="skip the robot workspace figures")
    be.set_defaults(func=run_bench)

    add_robot_commands(sub)
    add_fetch_ycb(sub)
    add_study(sub)
    return parser


def run_train(args) -> int:
    from dataclasses import replace

    from ohpl.agent import DQNConfig, load_agent, train
    from ohpl.env import TRAIN_MARGIN
    from ohpl.images import check_box, load_image, parse_box
    from ohpl.manifest import check_writable_dir
    from ohpl.network import parameter_counts

    image = load_image(args.image)
    box = check_box(parse_box(args.box), image.shape)
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder: give the agent file to write (e.g. {out / 'agent.pt'})")
    check_writable_dir(out.parent, "--out folder")
    config = DQNConfig(arch=args.arch, seed=args.seed)
    if args.episodes is not None:
        config = replace(config, episodes=args.episodes)
    if args.checkpoint_every is not None:
        config = replace(config, checkpoint_every=args.checkpoint_every)
    DQNConfig(**vars(config))  # re-validate after replace
    margin = TRAIN_MARGIN if args.margin is None else args.margin
    train(image, box, config, args.out, resume=args.resume, extra_metadata={"image": str(args.image)}, margin=margin)
    agent = load_agent(args.out)
    done, share = agent.metadata["progress"], parameter_counts(agent.net)
    print(f"wrote {args.out}: {config.arch}, {done['episode']} episodes, {done['step']} steps; "
          f"{share['total']:,} parameters, dynamic filter {share['filter']} ({100 * share['filter_share']:.3f} %)")
    return 0


def run_localise(args) -> int:
    from ohpl.agent import load_agent
    from ohpl.env import LocalisationEnv
    from ohpl.evaluate import localise, make_policy, rollout, start_boxes
    from ohpl.images import check_box, load_image, parse_box
    from ohpl.viz import check_gif_path

    image = load_image(args.image)
    box = check_box(parse_box(args.box), image.shape)
    if args.gif:
        check_gif_path(args.gif)
    policy = load_agent(args.agent) if args.agent else args.policy
    if args.policy is not None:
        make_policy(args.policy, LocalisationEnv(image, box), args.seed)  # validates the name
    result = localise(policy, image, box, trials=args.trials, seed=args.seed)
    result["policy"] = args.agent or args.policy
    if args.gif:
        from ohpl.viz import episode_frames, save_gif

        env = LocalisationEnv(image, box, terminate_on_success=False)
        pol = policy if not isinstance(policy, str) else make_policy(policy, env, args.seed)
        run = rollout(env, pol, start_boxes(image.shape, box, 1, args.seed)[0], args.seed, keep_states=True)
        save_gif(args.gif, episode_frames(image, run["boxes"], run["states"]))
        result["gif"] = args.gif
    if args.json:
        print(json.dumps(result))
    else:
        s = result["success"]
        print(f"{result['policy']}: " + ", ".join(f"J>={t}: {100 * v['success']:.1f}% (SE {100 * v['se']:.1f})"
                                              for t, v in s.items()))
        print(f"mean steps to J>0.8: {result['mean_steps_to_success']}, trials {result['trials']}")
    return 0


def run_bench(args) -> int:
    from ohpl.bench import bench

    result = bench(robot=not args.no_robot)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        return _fail(str(err))
    except KeyboardInterrupt:
        print("ohpl: interrupted (training resumes from its last checkpoint with --resume)", file=sys.stderr)
        return 130
