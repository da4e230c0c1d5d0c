"""``ohpl capture`` and ``ohpl reach``: registered into the main CLI by ``add_commands``."""

from __future__ import annotations

import json
from pathlib import Path

from ohpl.provenance.manifest import check_writable_dir
from ohpl.proxy.task import STARTS, T_MAX
from ohpl.proxy.viz import check_gif_path
from ohpl.robot.capture import capture
from ohpl.robot.deploy import ReachTrials, reach
from ohpl.robot.env import ReachEnv
from ohpl.robot.objects import describe, object_record, resolve_object
from ohpl.robot.scene import MOVE_SPEED, START_OFFSET, check_motion
from ohpl.robot.sim import LIGHTS, RENDERERS, check_choice


def add_commands(subparsers) -> None:
    cap = subparsers.add_parser("capture", help="capture I, its target box and the test images")
    cap.add_argument("--object", required=True, help="object name or path to a URDF/OBJ")
    cap.add_argument("--light", default="left", help=f"one of {', '.join(LIGHTS)} (default left)")
    cap.add_argument("--out", required=True, help="output folder")
    cap.add_argument("--renderer", default="auto", help=f"one of {', '.join(RENDERERS)} (default auto)")
    cap.add_argument("--robot-urdf", default=None, help="arm-with-gripper URDF (default: airo-models UR5e + 2F-85)")
    cap.set_defaults(func=run_capture)

    rea = subparsers.add_parser("reach", help="deploy an agent zero-shot in the robot workspace")
    rea.add_argument("--agent", required=True, help="agent file (agent.pt)")
    rea.add_argument("--object", required=True, help="object name or path to a URDF/OBJ")
    rea.add_argument("--start", default="M", help=f"one of {', '.join(STARTS)} (default M)")
    rea.add_argument("--light", default="left", help=f"one of {', '.join(LIGHTS)} (default left)")
    rea.add_argument("--moving", action="store_true", help="floating object with random velocity")
    rea.add_argument("--start-offset", type=float, default=START_OFFSET,
                     help=f"off-axis distance (m) of the 8 outer starts (default {START_OFFSET})")
    rea.add_argument("--move-speed", type=float, default=MOVE_SPEED,
                     help=f"floating object's largest speed per axis (m per step, default {MOVE_SPEED})")
    rea.add_argument("--trials", type=int, default=1, help="episodes from this start and light (default 1)")
    rea.add_argument("--seed", type=int, default=0, help="seed of the first episode, +1 each (default 0)")
    rea.add_argument("--renderer", default="auto", help=f"one of {', '.join(RENDERERS)} (default auto)")
    rea.add_argument("--robot-urdf", default=None, help="arm-with-gripper URDF (default: airo-models UR5e + 2F-85)")
    rea.add_argument("--json", action="store_true", help="print one JSON object")
    rea.add_argument("--gif", default=None, help="save the first trial as a GIF (workspace | hand-eye)")
    rea.add_argument("--other-object", action="store_true",
                     help="deploy even on an object other than the one the agent was trained on")
    rea.set_defaults(func=run_reach)


def _check(args) -> None:
    for name, value, valid in (("light", args.light, LIGHTS), ("renderer", args.renderer, RENDERERS),
                               ("start", getattr(args, "start", "M"), STARTS)):
        check_choice(name, value, tuple(valid))


def trained_object(agent_path, agent) -> dict | None:
    """The object an agent was trained on: the one it records, else, for an agent of a study's run
    folder (``<run>/train/<object>_<arch>_s<seed>.pt``), its capture's (set and name, no digest)."""
    if agent.metadata.get("object"):
        return agent.metadata["object"]
    path = Path(agent_path)
    label = path.stem.rsplit("_", 2)[0]
    manifest = path.parent.parent / "capture" / label / "manifest.json"
    if path.parent.name != "train" or not manifest.is_file():
        return None
    params = json.loads(manifest.read_text()).get("params", {})
    if params.get("object") != label or not params.get("object_source"):
        return None
    return {"set": params["object_source"], "name": label, "sha256": None}


def check_object(trained: dict | None, name: str, other_ok: bool) -> None:
    """Refuse to deploy an agent on an object other than the one it was trained on (``--other-object``
    allows it); an agent trained on one's own image names none and is not checked."""
    if not trained or other_ok:
        return
    target = object_record(resolve_object(name))
    same = (target["set"], target["name"]) == (trained["set"], trained["name"])
    if not same or trained["sha256"] not in (None, target["sha256"]):
        raise ValueError(f"the agent was trained on {describe(trained)}, --object {name} is {describe(target)}: "
                         f"pass --other-object to deploy it there")


def run_capture(args) -> int:
    _check(args)
    check_writable_dir(args.out)
    res = capture(args.object, args.out, args.light, args.renderer, args.robot_urdf)
    x, y, w = res["box"]
    print(f"wrote {res['image']} (renderer {res['renderer']}), target box x={x} y={y} w={w}, "
          f"{len(res['test_boxes'])} test images")
    return 0


def run_reach(args) -> int:
    from ohpl.proxy.agent import load_agent  # deferred: PyTorch, which capture and --help need not load

    _check(args)
    check_motion(args.start_offset, args.move_speed)
    if args.trials < 1:
        raise ValueError(f"--trials must be at least 1, got {args.trials}")
    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    if args.gif:
        check_gif_path(args.gif)
    if not Path(args.agent).is_file():
        raise ValueError(f"agent file not found: {args.agent}")
    agent = load_agent(args.agent, device=args.device)
    check_object(trained_object(args.agent, agent), args.object, args.other_object)
    env = ReachEnv(args.object, "moving" if args.moving else "static", args.start, args.light, args.renderer,
                   args.robot_urdf, start_offset=args.start_offset, move_speed=args.move_speed)
    try:
        res = reach(agent.act, env, ReachTrials(args.start, args.light, args.trials, args.seed), args.gif,
                    progress=True)
    finally:
        env.close()
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['object']} ({res['object_set']}) {res['mode']} start {res['start']} light {res['light']}: "
              f"success {100 * res['success_ratio']:.1f}% (SE {100 * res['se']:.1f}) over {res['trials']} "
              f"trials, mean {res['mean_steps']:.1f} of {T_MAX} steps")
    return 0
