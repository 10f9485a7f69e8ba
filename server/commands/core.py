"""``clp train``, ``clp recognize``, ``clp evaluate``: the paper's pipeline on files."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

logger = logging.getLogger(__name__)

THRESHOLD_HELP = "decision threshold Υ: decide once rs_top1 / rs_top2 exceeds it"
WORKERS_HELP = "number of processes; 1 works in this one"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="learn one CLP per action from a data set's training split",
        description=(
            "Learn one Closed Loop Primitive per action (its LWPR forcing term and goal "
            "offset) from the training recordings of a data set, with early stopping on a "
            "validation split, and write the model set to a folder."
        ),
    )
    p.add_argument("dataset", metavar="DATASET_DIR", help="data set folder (a manifest.json)")
    p.add_argument(
        "--out", required=True, metavar="MODEL_DIR", help="folder to write the models to"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the training")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help=WORKERS_HELP)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "recognize",
        help="recognize the action in one recording, online",
        description=(
            "Feed one recording's wrist marker to the online recognizer sample by sample and "
            "print the recognition signal of every action–object hypothesis over time, and "
            "the decision: the first time rs_top1 / rs_top2 exceeds Υ."
        ),
    )
    p.add_argument("models", metavar="MODEL_DIR", help="a model set written by clp train")
    p.add_argument("recording", metavar="RECORDING.csv", help="the recording to recognize")
    p.add_argument("--threshold", type=float, default=4.0, help=THRESHOLD_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser(
        "evaluate",
        help="success rate and confusion on a data set split",
        description=(
            "Recognize every recording of a data set split, optionally occluded or replayed "
            "faster or slower, and print the success rate, the undecided count, the mean "
            "fraction of the movement seen at the decision and the confusion matrix."
        ),
    )
    p.add_argument("models", metavar="MODEL_DIR", help="a model set written by clp train")
    p.add_argument("dataset", metavar="DATASET_DIR", help="data set folder (a manifest.json)")
    p.add_argument(
        "--split", default="test", choices=["train", "test", "all"], help="recordings to use"
    )
    p.add_argument("--threshold", type=float, default=4.0, help=THRESHOLD_HELP)
    p.add_argument(
        "--occlusion",
        default="none",
        choices=["none", "begin", "middle", "end"],
        help="where in the movement the wrist marker is hidden",
    )
    p.add_argument(
        "--occluded-fraction",
        type=float,
        default=0.0,
        metavar="F",
        help="fraction of the movement's duration hidden, in [0, 1)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="M",
        help="replay speed, a multiple of the recorded one (2: twice as fast)",
    )
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help=WORKERS_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_evaluate)


def train_with_progress(dataset_dir: str, out: str, seed: int = 0, workers: int = 2):
    """Train and save a model set, with a progress bar on stderr; returns the ModelSet."""
    from tqdm import tqdm

    from clp.learning import TrainingConfig, train_model_set
    from clp.model_io import save_model_set
    from clp.recordings import read_dataset

    dataset = read_dataset(dataset_dir)
    config = TrainingConfig()
    total = len(dataset.actions) if workers > 1 else len(dataset.actions) * config.max_epochs
    bar = tqdm(
        total=total,
        desc="training",
        unit="action" if workers > 1 else "epoch",
        disable=not logger.isEnabledFor(logging.INFO),
    )

    def progress(action: str, epoch: int, score: float) -> None:
        bar.set_postfix_str(f"{action} epoch {epoch} val nMSE {score:.4f}")
        bar.update(1)

    try:
        model_set = train_model_set(dataset, config, seed=seed, workers=workers, progress=progress)
    finally:
        bar.close()
    save_model_set(model_set, out)
    return model_set


def cmd_train(args: argparse.Namespace) -> int:
    import numpy as np

    model_set = train_with_progress(args.dataset, args.out, args.seed, args.workers)
    for name in model_set.actions:
        m = model_set.models[name]
        rfs = "/".join(str(n) for n in m.forcing_model.num_rfs)
        print(
            f"{name}: {m.n_demonstrations} demos, {m.epochs} epochs, val nMSE "
            f"{m.validation_nmse:.4f}, RFs {rfs}, goal offset "
            f"{np.array2string(m.goal_offset, precision=3)}"
        )
    logger.info("wrote %s", args.out)
    return 0


def cmd_recognize(args: argparse.Namespace) -> int:
    import numpy as np

    from clp.model_io import load_model_set
    from clp.recognition import RecognitionConfig, recognize
    from clp.recordings import read_recording

    model_set = load_model_set(args.models)
    rec = read_recording(args.recording, objects=model_set.objects)
    objects = {o: rec.object_position(o) for o in model_set.objects}
    result = recognize(
        model_set, rec.t, rec.wrist, objects, RecognitionConfig(threshold=args.threshold)
    )
    d = result.decision
    decision = None
    if d is not None:
        decision = {"action": d.action, "object": d.object, "label": d.label, "t": d.t}
    if args.json:
        out = {
            "recording": args.recording,
            "labels": list(result.labels),
            "onset_time": result.onset_time,
            "t": result.t.tolist(),
            "signals": np.round(result.signals, 6).tolist(),
            "decision": decision,
        }
        json.dump(out, sys.stdout)
        print()
        return 0
    print("t       " + " ".join(f"{lab:>7}" for lab in result.labels))
    step = max(1, len(result.t) // 40)
    for i in range(0, len(result.t), step):
        print(f"{result.t[i]:6.2f}  " + " ".join(f"{s:7.3f}" for s in result.signals[i]))
    if d is None:
        print("decision: none (undecided)")
    else:
        print(f"decision: {d.label} at t = {d.t:.2f} s (onset {result.onset_time:.2f} s)")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from clp.evaluation import Condition, evaluate
    from clp.model_io import load_model_set
    from clp.recognition import RecognitionConfig
    from clp.recordings import read_dataset

    model_set = load_model_set(args.models)
    dataset = read_dataset(args.dataset)
    recs = {"train": dataset.train, "test": dataset.test}.get(args.split, lambda: None)()
    if recs is None:
        recs = dataset.recordings
    condition = Condition(args.occlusion, args.occluded_fraction, args.speed)
    result = evaluate(
        model_set, recs, condition, RecognitionConfig(threshold=args.threshold), args.workers
    )
    summary = result.to_dict()
    if args.json:
        json.dump(summary, sys.stdout)
        print()
        return 0
    frac = result.mean_decision_fraction
    print(
        f"n = {result.n}, success rate = {result.success_rate:.3f}, "
        f"undecided = {result.undecided}, mean decision fraction = "
        f"{'n/a' if frac is None else f'{frac:.3f}'}"
    )
    cols = summary["confusion"]["columns"]
    print("true \\ decided " + " ".join(f"{c[:6]:>6}" for c in cols))
    for lab, row in zip(result.labels, summary["confusion"]["matrix"], strict=True):
        print(f"{lab:>14} " + " ".join(f"{v:6d}" for v in row))
    return 0
