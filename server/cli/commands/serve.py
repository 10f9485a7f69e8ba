"""``clp serve``: the game server (FastAPI + the viser scene), training default models if needed."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

logger = logging.getLogger(__name__)

#: What the server's own log lines look like (it runs for hours: each line has its time).
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="run the game server (trains the default models on first use)",
        description=(
            "Serve the landing page, the 3-D game and the REST/WebSocket API. Without a "
            "trained model set in --models, trains one from --dataset first (15–30 s) and "
            "writes it there. Settings not given here come from CLP_* environment variables "
            "(docs/server.md); what the server writes goes under CLP_HOME."
        ),
    )
    p.add_argument("--host", default=None, help="interface to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="HTTP port (default 8000)")
    p.add_argument(
        "--models",
        default=None,
        metavar="DIR",
        help="trained model set to load (default: $CLP_HOME/models/paper-protocol)",
    )
    p.add_argument(
        "--dataset",
        default=None,
        metavar="DIR",
        help="data set to train from and replay (default: the packaged paper-protocol set)",
    )
    p.add_argument("--viser-port", type=int, default=None, help="viser's own port (default 8081)")
    p.add_argument("--max-sessions", type=int, default=None, help="games at once (default 4)")
    p.add_argument("--no-scene", action="store_true", help="REST/WebSocket only, no 3-D scene")
    p.add_argument(
        "--log-level",
        default=None,
        choices=["debug", "info", "warning", "error"],
        help="level of the server's log (default: info, or as set by -v/-q)",
    )
    p.set_defaults(func=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from clp.model_io import load_model_set, model_set_exists
    from server.cli.commands.core import train_with_progress
    from server.settings import Settings
    from server.web.app import create_app
    from server.web.protocol import timed_protocol

    root = logging.getLogger()
    if args.log_level is not None:
        root.setLevel(args.log_level.upper())
    level = logging.getLevelName(root.getEffectiveLevel()).lower()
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
        logger.info(
            "no trained models in %s: training from %s", settings.models_dir, settings.dataset_dir
        )
        train_with_progress(str(settings.dataset_dir), str(settings.models_dir))
        logger.info("wrote %s", settings.models_dir)
    try:  # verified here, so a damaged set is one clear line rather than a start-up traceback
        model_set = load_model_set(settings.models_dir)
    except ValueError as exc:
        raise ValueError(
            f"cannot load the models: {exc}; retrain them (clp train {settings.dataset_dir} "
            f"--out {settings.models_dir}) or remove the folder for clp serve to train it"
        ) from exc
    logger.info("CLP game server: %s  (API docs: %sdocs)", settings.url, settings.url)
    formatters = [(h, h.formatter) for h in root.handlers]
    for handler, _ in formatters:
        handler.setFormatter(logging.Formatter(LOG_FORMAT))
    try:
        uvicorn.run(
            create_app(settings, model_set),
            workers=1,
            reload=False,
            log_level=level if level in ("debug", "info", "warning", "error") else "info",
            http=timed_protocol(settings.header_timeout_s, settings.body_timeout_s),
            **settings.uvicorn_options(),  # type: ignore[arg-type]
        )
    finally:
        for handler, formatter in formatters:
            handler.setFormatter(formatter)
    return 0
