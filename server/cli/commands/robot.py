"""``clp render-scene``: a still of the simulated iCub, offscreen, to a PNG."""

from __future__ import annotations

import argparse
import logging

logger = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render-scene",
        help="render the simulated iCub scene to a PNG (offscreen: EGL, or OSMesa)",
        description=(
            "Render the MuJoCo scene offscreen. MUJOCO_GL=egl or MUJOCO_GL=osmesa picks the "
            "backend (default: EGL, falling back to OSMesa)."
        ),
    )
    p.add_argument("out", metavar="OUT.png", help="the PNG to write")
    p.add_argument("--eyes-closed", action="store_true", help="render with the eyelids shut")
    p.add_argument("--width", type=int, default=640, help="image width (pixels)")
    p.add_argument("--height", type=int, default=480, help="image height (pixels)")
    p.add_argument(
        "--camera",
        default="overview",
        help="overview, actor, side, or face (a close-up fixed to the head); default overview",
    )
    p.add_argument(
        "--action",
        choices=["L", "R", "T", "B"],
        help="show the counter action to this action (with --object) after --seconds, "
        "the actor's wrist (a skin-coloured ball) at the end of its own action",
    )
    p.add_argument("--object", choices=["LO", "RO"], default="LO", help="the object of --action")
    p.add_argument("--seconds", type=float, default=2.0, help="time after the decision (s)")
    p.add_argument("--no-shadows", action="store_true", help="faster on a software renderer")
    p.set_defaults(func=cmd_render_scene)


def cmd_render_scene(args: argparse.Namespace) -> int:
    from server.robot.render import SceneRenderer, save_png
    from server.robot.robot import Robot

    if args.width <= 0 or args.height <= 0:
        raise ValueError(f"--width and --height must be > 0, got {args.width} × {args.height}")
    robot = Robot()
    if args.action is not None:
        # The actor's wrist where its action ends; the robot's hand opposite.
        obj = robot.layout.object_position(args.object)
        robot.update_actor(obj + robot.models.goal_offset(args.action))
        robot.decide(args.action, args.object)
        robot.run(args.seconds)
    if args.eyes_closed:
        robot.set_eyelids(0.0)
    renderer = SceneRenderer(robot.model, args.width, args.height, shadows=not args.no_shadows)
    with renderer:
        image = renderer.render(robot.data, args.camera)
    path = save_png(image, args.out)
    logger.info("wrote %s", path)
    return 0
