"""``clp generate-recordings`` and ``clp import-c3d``: producing recordings.

``clp generate-recordings OUT_DIR [--seed N] [--variant | --tempo | --actors]`` writes the
synthetic paper-protocol data set (``clp.synthetic``), or the multi-actor one
(``clp.synthetic_actors``), to a folder; ``clp import-c3d``
converts the markers of a C3D file to one recording CSV (``clp.c3d_import``).
The format is described in ``docs/recordings.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path

logger = logging.getLogger(__name__)

#: Decimals of the generated CSVs: 1 mm (rounding error 0.3 mm RMS, well below the
#: 1–1.6 mm marker noise), which keeps a data set under 10 MB.
GENERATED_DECIMALS = 3


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``generate-recordings`` and ``import-c3d`` to the ``clp`` command line."""
    gen = sub.add_parser(
        "generate-recordings",
        help="write the synthetic paper-protocol data set to a folder",
        description=(
            "Generate the synthetic data set of the paper's protocol (§III-B): 4 actions × "
            "2 objects, 108 training recordings per action and 25 test recordings per "
            "action–object pair (or, with --actors, the multi-actor set split by actor). "
            "Deterministic for a seed."
        ),
    )
    gen.add_argument("out_dir", metavar="OUT_DIR", type=Path, help="destination folder")
    gen.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    preset = gen.add_mutually_exclusive_group()
    preset.add_argument(
        "--variant",
        action="store_true",
        help="use ProtocolConfig.variant(): slower, more curved, noisier reaches",
    )
    preset.add_argument(
        "--tempo",
        action="store_true",
        help="use ProtocolConfig.tempo(): the default reaches with ±30 %% tempo variation "
        "per recording",
    )
    preset.add_argument(
        "--actors",
        action="store_true",
        help="use MultiActorConfig(): 8 simulated actors with their own styles, objects that "
        "move per recording, split by actor (clp.synthetic_actors)",
    )
    gen.add_argument("--name", help="data-set name (default: the folder's name)")
    gen.set_defaults(func=generate_recordings)

    imp = sub.add_parser(
        "import-c3d",
        help="convert a C3D motion-capture file to a recording CSV",
        description=(
            "Pick the wrist and object markers of a C3D file by label and write them as a "
            "recording CSV in metres, scene frame; invalid points become empty cells."
        ),
    )
    imp.add_argument("c3d", metavar="FILE.c3d", type=Path, help="the C3D file")
    imp.add_argument("--wrist", required=True, metavar="LABEL", help="label of the wrist marker")
    imp.add_argument(
        "--object",
        dest="objects",
        action="append",
        default=[],
        metavar="NAME=LABEL",
        help="an object and the label of its marker (repeatable), e.g. LO=cup_left",
    )
    imp.add_argument(
        "--out", required=True, type=Path, metavar="RECORDING.csv", help="the CSV to write"
    )
    imp.add_argument(
        "--axes",
        default="x,y,z",
        help="scene x,y,z as signed lab axes, e.g. '-y,x,z' (default: lab frame = scene frame)",
    )
    imp.add_argument(
        "--offset",
        default="0,0,0",
        metavar="X,Y,Z",
        help="metres added after the axis mapping (default 0,0,0)",
    )
    imp.add_argument("--2d", dest="two_d", action="store_true", help="keep scene x and y only")
    imp.set_defaults(func=import_c3d)


def generate_recordings(args: argparse.Namespace) -> int:
    """Handler of ``clp generate-recordings``."""
    from clp.recordings import write_dataset
    from clp.synthetic import ProtocolConfig, generate_dataset

    out: Path = args.out_dir
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    preset = next((p for p in ("variant", "tempo", "actors") if getattr(args, p)), "default")
    name = args.name or out.resolve().name
    if preset == "actors":
        from clp.synthetic_actors import MultiActorConfig, generate_multi_actor_dataset

        dataset = generate_multi_actor_dataset(MultiActorConfig(), seed=args.seed, name=name)
    else:
        config = {
            "default": ProtocolConfig,
            "variant": ProtocolConfig.variant,
            "tempo": ProtocolConfig.tempo,
        }[preset]()
        dataset = generate_dataset(config, seed=args.seed, name=name)
    generator = dict(dataset.generator or {})
    generator["preset"] = preset
    where = "OUT_DIR" if out.is_absolute() else out.as_posix()
    command = f"clp generate-recordings {where} --seed {args.seed}"
    generator["command"] = command + ("" if preset == "default" else f" --{preset}")
    generator["decimals"] = GENERATED_DECIMALS
    dataset = dataclasses.replace(dataset, generator=generator)
    write_dataset(out, dataset, decimals=GENERATED_DECIMALS)
    logger.info("wrote %d recordings to %s", len(dataset), out)
    return 0


def _parse_objects(specs: list[str]) -> dict[str, str]:
    objects: dict[str, str] = {}
    for spec in specs:
        name, sep, label = spec.partition("=")
        if not sep or not name.strip() or not label.strip():
            raise ValueError(f"--object must be NAME=LABEL, got {spec!r}")
        if name.strip() in objects:
            raise ValueError(f"--object {name.strip()!r} given twice")
        objects[name.strip()] = label.strip()
    return objects


def _parse_offset(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--offset must be X,Y,Z in metres, got {text!r}") from None
    if len(values) != 3:
        raise ValueError(f"--offset must be X,Y,Z in metres, got {text!r}")
    return values[0], values[1], values[2]


def import_c3d(args: argparse.Namespace) -> int:
    """Handler of ``clp import-c3d``."""
    from clp.c3d_import import import_c3d as run_import

    rec = run_import(
        args.c3d,
        args.out,
        args.wrist,
        _parse_objects(args.objects),
        axes=tuple(a.strip() for a in args.axes.split(",")),
        offset=_parse_offset(args.offset),
        dims=2 if args.two_d else 3,
    )
    logger.info("wrote %s: %d frames, %d objects", args.out, rec.n_samples, len(rec.objects))
    return 0
