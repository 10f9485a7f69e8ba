"""``clp train``, ``clp recognize``, ``clp evaluate``: the paper's pipeline on files."""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="learn one CLP per action from a data set's training split")
    p.add_argument("dataset", metavar="DATASET_DIR")
    p.add_argument("--out", required=True, metavar="MODEL_DIR")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("recognize", help="recognize the action in one recording, online")
    p.add_argument("models", metavar="MODEL_DIR")
    p.add_argument("recording", metavar="RECORDING.csv")
    p.add_argument("--threshold", type=float, default=4.0, help="Υ (default 4)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser("evaluate", help="success rate and confusion on a data set split")
    p.add_argument("models", metavar="MODEL_DIR")
    p.add_argument("dataset", metavar="DATASET_DIR")
    p.add_argument("--split", default="test", choices=["train", "test", "all"])
    p.add_argument("--threshold", type=float, default=4.0, help="Υ (default 4)")
    p.add_argument("--occlusion", default="none", choices=["none", "begin", "middle", "end"])
    p.add_argument("--occluded-fraction", type=float, default=0.0, metavar="F")
    p.add_argument("--speed", type=float, default=1.0, metavar="M")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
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
    bar = tqdm(total=total, desc="training", unit="action" if workers > 1 else "epoch")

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
    model_set = train_with_progress(args.dataset, args.out, args.seed, args.workers)
    for name in model_set.actions:
        m = model_set.models[name]
        rfs = "/".join(str(n) for n in m.forcing_model.num_rfs)
        print(
            f"{name}: {m.n_demonstrations} demos, {m.epochs} epochs, val nMSE "
            f"{m.validation_nmse:.4f}, RFs {rfs}, goal offset "
            f"{np.array2string(m.goal_offset, precision=3)}"
        )
    print(f"wrote {args.out}")
    return 0


def cmd_recognize(args: argparse.Namespace) -> int:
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
