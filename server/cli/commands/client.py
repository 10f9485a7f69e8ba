"""``clp client play``: play recordings against a running game server, headlessly."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "client",
        help="a headless player for a running game server",
        description="Play a running game server from the command line, without a browser.",
    )
    client_sub = p.add_subparsers(dest="client_command", metavar="ACTION", required=True)
    play = client_sub.add_parser(
        "play",
        help="play recordings and report what the robot decided and did",
        description=(
            "Stream each recording's wrist marker to the server as a mocap stream would "
            "(real time by default) and print iCub's decision, blink and counter action."
        ),
    )
    play.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING.csv",
        help="recording files; a data-set folder plays its test split",
    )
    play.add_argument(
        "--server", default="http://127.0.0.1:8000", metavar="URL", help="the game server"
    )
    play.add_argument(
        "--fast",
        action="store_true",
        help="stream as fast as the server accepts (default: real time)",
    )
    play.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="decision threshold Υ: decide once rs_top1 / rs_top2 exceeds it "
        "(default: the server's)",
    )
    play.add_argument("--json", action="store_true", help="print one JSON summary")
    play.set_defaults(func=cmd_play)


def cmd_play(args: argparse.Namespace) -> int:
    from server.client import GameClient, expand_paths, load_recording, summary

    paths = expand_paths(args.recordings)
    if not paths:
        raise ValueError("no recordings to play")
    results = []
    with GameClient(args.server, threshold=args.threshold) as client:
        for path in paths:
            result = client.play(load_recording(path), realtime=not args.fast)
            results.append(result)
            if not args.json:
                print(result.describe(), flush=True)
    out = summary(results)
    if args.json:
        json.dump(out, sys.stdout)
        print()
    else:
        mean = out["mean_decision_fraction"]
        when = "" if mean is None else f", decided at {100 * mean:.0f} % of the movement on average"
        print(
            f"{out['n']} played: {out['right']} right, {out['wrong']} wrong, {out['late']} late "
            f"(after the reach), {out['undecided']} undecided — success rate "
            f"{out['success_rate']:.3f}{when}"
        )
    return 0
