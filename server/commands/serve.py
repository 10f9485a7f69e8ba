"""``clp serve``: the game server (FastAPI + the viser scene), training default models if needed."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from server.settings import Settings


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="run the game server (trains the default models on first use)",
        description="Serve the landing page, the 3-D game and the REST/WebSocket API.",
    )
    p.add_argument("--host", default=None, help="interface to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="HTTP port (default 8000)")
    p.add_argument("--models", default=None, metavar="DIR", help="trained model set to load")
    p.add_argument("--dataset", default=None, metavar="DIR", help="data set to train from")
    p.add_argument("--viser-port", type=int, default=None, help="viser's own port (default 8081)")
    p.add_argument("--max-sessions", type=int, default=None, help="games at once (default 4)")
    p.add_argument("--no-scene", action="store_true", help="REST/WebSocket only, no 3-D scene")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    p.set_defaults(func=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from clp.model_io import load_model_set, model_set_exists
    from server.app import create_app
    from server.commands.core import train_with_progress

    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    settings = Settings.from_env().replace(
        host=args.host,
        port=args.port,
        models_dir=None if args.models is None else Path(args.models),
        dataset_dir=None if args.dataset is None else Path(args.dataset),
        viser_port=args.viser_port,
        max_sessions=args.max_sessions,
        scene=False if args.no_scene else None,
    )
    if not model_set_exists(settings.models_dir):
        print(f"no trained models in {settings.models_dir}: training from {settings.dataset_dir}")
        train_with_progress(str(settings.dataset_dir), str(settings.models_dir))
        print(f"wrote {settings.models_dir}")
    try:  # verified here, so a damaged set is one clear line rather than a start-up traceback
        model_set = load_model_set(settings.models_dir)
    except ValueError as exc:
        print(
            f"clp serve: cannot load the models: {exc}\n"
            f"retrain them (clp train {settings.dataset_dir} --out {settings.models_dir}) "
            "or remove the folder for clp serve to train it",
            file=sys.stderr,
        )
        return 2
    print(f"CLP game server: {settings.url}  (API docs: {settings.url}docs)", flush=True)
    uvicorn.run(
        create_app(settings, model_set),
        workers=1,
        reload=False,
        log_level=args.log_level,
        **settings.uvicorn_options(),  # type: ignore[arg-type]
    )
    return 0
