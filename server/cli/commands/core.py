"""``clp train``, ``clp recognize``, ``clp evaluate``: the paper's pipeline on files."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

logger = logging.getLogger(__name__)

THRESHOLD_HELP = "decision threshold Υ: decide once rs_top1 / rs_top2 exceeds it"
DATASET_HELP = "data set folder (a manifest.json)"
MODELS_HELP = "a model set written by clp train"


def register(sub: argparse._SubParsersAction) -> None:
    workers = min(2, os.cpu_count() or 1)
    p = sub.add_parser(
        "train",
        help="learn one CLP per action from a data set's training split",
        description=(
            "Learn one CLP per action from the training split (test recordings are not "
            "read), after choosing the recognizers' defaults (causal window; κ and c of the "
            "default recognizer; τ of the paper's) by cross-validation over start positions "
            "inside the training split (clp tune). A value given by flag overrides the choice."
        ),
    )
    p.add_argument("dataset", metavar="DATASET_DIR", help=DATASET_HELP)
    p.add_argument("--out", required=True, metavar="MODEL_DIR", help="folder to write")
    p.add_argument("--seed", type=int, default=0, help="seeds training (default 0)")
    p.add_argument("--workers", type=int, default=workers, help=f"processes (default {workers})")
    p.add_argument(
        "--no-tune",
        action="store_true",
        help="skip the cross-validation; keep the library's recognition defaults",
    )
    p.add_argument(
        "--causal-window",
        type=float,
        metavar="S",
        help="causal window (s) instead of the tuned one (default: tuned)",
    )
    p.add_argument(
        "--error-path-constant",
        type=float,
        metavar="K",
        help="κ of the default recognizer instead of the tuned one (default: tuned)",
    )
    p.add_argument(
        "--velocity-weight",
        type=float,
        metavar="C",
        help="c of the default recognizer instead of the tuned one (default: tuned)",
    )
    p.add_argument(
        "--support-weight",
        type=float,
        metavar="MU",
        help="μ of the default recognizer's data-support term instead of the tuned one "
        "(0: without it; default: tuned)",
    )
    p.add_argument(
        "--error-time-constant",
        type=float,
        metavar="T",
        help="τ (s) of the paper's recognizer instead of the tuned one (default: tuned)",
    )
    p.add_argument(
        "--init-d",
        type=float,
        metavar="D",
        help="LWPR's initial distance metric on inputs scaled by their half ranges "
        "(default 10: a new receptive field is ~0.32 of each input's half range wide)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "tune",
        help="choose the recognizer's defaults by cross-validation on the training split",
        description=(
            "k-fold cross-validation over start positions inside the training split "
            "(clp.tuning): the causal window, κ and c of the default recognizer with the best "
            "held-out success at Υ (averaged over plain, 0.5×, 2× and 40 %% occluded at the "
            "beginning and the end) among those deciding before --max-decision-fraction of "
            "the movement on average, and τ of the paper's recognizer by the same rule. "
            "Reads no test recording; prints the grid and the choice."
        ),
    )
    p.add_argument("dataset", metavar="DATASET_DIR", help=DATASET_HELP)
    p.add_argument("--folds", type=int, default=3, help="folds (default 3)")
    p.add_argument(
        "--max-decision-fraction",
        type=float,
        default=0.4,
        metavar="F",
        help="largest acceptable mean decision fraction of plain observations (default 0.4)",
    )
    p.add_argument("--seed", type=int, default=0, help="seeds folds and training (default 0)")
    p.add_argument("--workers", type=int, default=workers, help=f"processes (default {workers})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser(
        "recognize",
        help="recognize the action in one recording, online",
        description=(
            "Recognize one recording's wrist marker as the online recognizer sees it and "
            "print the recognition signal of every action–object hypothesis over time, and "
            "the decision: the first time rs_top1 / rs_top2 exceeds Υ."
        ),
    )
    p.add_argument("models", metavar="MODEL_DIR", help=MODELS_HELP)
    p.add_argument("recording", metavar="RECORDING.csv", help="the recording to recognize")
    p.add_argument("--threshold", type=float, default=4.0, help=THRESHOLD_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser(
        "evaluate",
        help="success rate and confusion on a data set split",
        description=(
            "Recognize every recording of a split under the paper's protocol: the "
            "observation ends where the movement ends (§IV.B), so a decision must come "
            "before it; with --observe-rest the rest at the goal is observed too and a "
            "decision after the movement's end is counted as late, not as a success."
        ),
    )
    p.add_argument("models", metavar="MODEL_DIR", help=MODELS_HELP)
    p.add_argument("dataset", metavar="DATASET_DIR", help=DATASET_HELP)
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
    p.add_argument(
        "--observe-rest",
        action="store_true",
        help="keep the samples after the movement's end (late decisions are not successes)",
    )
    p.add_argument(
        "--recognizer",
        default="default",
        choices=["default", "paper"],
        help="default: the speed-invariant recognizer (tempo bank, errors along the path); "
        "paper: positions at equal time stamps, errors over time (eq. 11)",
    )
    p.add_argument("--workers", type=int, default=workers, help=f"processes (default {workers})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_evaluate)


def train_with_progress(
    dataset_dir: str,
    out: str,
    seed: int = 0,
    workers: int = 2,
    tune: bool = True,
    overrides: dict[str, float] | None = None,
    init_D: float | None = None,
):
    """Tune (unless ``tune`` is False), train and save a model set, with progress on
    stderr; returns the ModelSet. Only the training split is read.

    ``overrides`` (``causal_window_s``, ``error_path_constant``, ``velocity_weight``,
    ``support_weight``, ``error_time_constant``) replace the tuned or default values;
    ``init_D`` replaces LWPR's initial distance metric (``TrainingConfig.init_D``) in tuning
    and training."""
    from tqdm import tqdm

    from clp.learning import TrainingConfig, train_model_set
    from clp.model_io import save_model_set
    from clp.recordings import read_dataset
    from clp.tuning import TuningConfig, apply_tuning
    from clp.tuning import tune as tune_defaults

    check_overrides(overrides or {})
    dataset = read_dataset(dataset_dir, splits=("train",))
    if init_D is not None and not init_D > 0:
        raise ValueError(f"init_D must be > 0, got {init_D}")
    config = TrainingConfig() if init_D is None else TrainingConfig(init_D=init_D)
    result = None
    if tune:
        result = tune_defaults(
            dataset, config, TuningConfig(seed=seed), workers, lambda m: logger.info("tune: %s", m)
        )
        logger.info("tune: %s", describe_choice(result))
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
    if result is not None:
        model_set = apply_tuning(model_set, dataset.train(), result)
    if overrides:
        model_set = override_defaults(model_set, dataset.train(), overrides)
    save_model_set(model_set, out)
    return model_set


def check_overrides(overrides: dict[str, float]) -> None:
    """Raise ValueError naming the first unknown or out-of-range recognition default."""
    known = {
        "causal_window_s", "error_path_constant", "velocity_weight", "support_weight",
        "error_time_constant",
    }  # fmt: skip
    unknown = set(overrides) - known
    if unknown:
        raise ValueError(f"unknown recognition defaults {sorted(unknown)}; known {sorted(known)}")
    for name, value in overrides.items():
        low = 0.0 if name in ("velocity_weight", "support_weight") else None
        if not (value >= 0 if low is not None else value > 0):
            raise ValueError(f"{name} must be {'>= 0' if low is not None else '> 0'}, got {value}")


def override_defaults(model_set, recordings, overrides: dict[str, float]):
    """The model set with the given recognition defaults; recorded in its tuning record."""
    from dataclasses import replace

    from clp.tuning import with_causal_window

    check_overrides(overrides)
    if "causal_window_s" in overrides:
        model_set = with_causal_window(model_set, recordings, overrides["causal_window_s"])
    fields = {k: v for k, v in overrides.items() if k != "causal_window_s"}
    tuning = dict(model_set.tuning or {}) | {"overrides": dict(overrides)}
    return replace(model_set, tuning=tuning, **fields)


def describe_choice(result) -> str:
    """One line: what the tuning chose and how it scored on the held-out folds."""

    def frac(c) -> str:
        return "n/a" if c.mean_decision_fraction is None else f"{c.mean_decision_fraction:.3f}"

    c, p = result.chosen, result.chosen_paper
    return (
        f"chose causal window = {c.causal_window_s:g} s, κ = {c.error_scale:g}, velocity "
        f"weight c = {c.velocity_weight:g}, support weight μ = {c.support_weight:g} "
        f"(held-out success {c.success_rate:.3f}, undecided "
        f"{c.undecided}, mean decision fraction {frac(c)}, score {c.score:.3f}); the paper's "
        "recognizer τ = "
        f"{p.error_scale:g} s ({p.success_rate:.3f} at {frac(p)}); {result.config.folds} folds "
        f"over {result.n_groups} start positions, {result.n_recordings} training recordings"
    )


def cmd_train(args: argparse.Namespace) -> int:
    import numpy as np

    from clp.recognition import (
        RecognitionConfig,
        error_scale,
        error_time_constant,
        support_weight,
    )

    overrides = {
        name: value
        for name, value in (
            ("causal_window_s", args.causal_window),
            ("error_path_constant", args.error_path_constant),
            ("velocity_weight", args.velocity_weight),
            ("support_weight", args.support_weight),
            ("error_time_constant", args.error_time_constant),
        )
        if value is not None
    }
    model_set = train_with_progress(
        args.dataset,
        args.out,
        args.seed,
        args.workers,
        tune=not args.no_tune,
        overrides=overrides,
        init_D=args.init_d,
    )
    sigma, cv = error_scale(RecognitionConfig(), model_set)
    if args.json:
        out = {
            "out": args.out,
            "dataset": model_set.dataset_name,
            "actions": {
                name: {
                    "demonstrations": m.n_demonstrations,
                    "epochs": m.epochs,
                    "validation_nmse": m.validation_nmse,
                    "receptive_fields": list(m.forcing_model.num_rfs),
                    "goal_offset": m.goal_offset.tolist(),
                }
                for name, m in model_set.models.items()
            },
            "length_scale": model_set.length_scale,
            "time_scale": model_set.time_scale,
            "K": model_set.primitive.K,
            "D": model_set.primitive.D,
            "onset_speed": model_set.onset_speed,
            "online_onset_speed": model_set.online_onset_speed,
            "error_path_constant": sigma,
            "velocity_weight": cv,
            "support_weight": support_weight(RecognitionConfig(), model_set),
            "error_time_constant": error_time_constant(RecognitionConfig(), model_set),
            "causal_window_s": model_set.smoothing.causal_window_s,
            "lwpr": {
                "init_D": model_set.training.init_D,
                "input_half_ranges": {
                    name: np.asarray(m.forcing_model.config.norm_in, dtype=float).tolist()
                    for name, m in model_set.models.items()
                },
            },
            "tuning": model_set.tuning,
        }
        json.dump(out, sys.stdout)
        print()
        logger.info("wrote %s", args.out)
        return 0
    for name in model_set.actions:
        m = model_set.models[name]
        rfs = "/".join(str(n) for n in m.forcing_model.num_rfs)
        print(
            f"{name}: {m.n_demonstrations} demos, {m.epochs} epochs, val nMSE "
            f"{m.validation_nmse:.4f}, RFs {rfs}, goal offset "
            f"{np.array2string(m.goal_offset, precision=3)}"
        )
    tau = error_time_constant(RecognitionConfig(), model_set)
    tuned = bool(model_set.tuning and "chosen" in model_set.tuning)
    source = "tuned on the training split" if tuned else "library defaults"
    if model_set.tuning and "overrides" in model_set.tuning:
        source += ", with " + ", ".join(
            f"{k} = {v:g}" for k, v in model_set.tuning["overrides"].items()
        )
    p = model_set.primitive
    print(
        f"derived from the demonstrations: time scale {model_set.time_scale:.3g} (K = {p.K:.3g}, "
        f"D = {p.D:.3g}), length scale ℓ = {model_set.length_scale:.3g}, onset/end speed "
        f"{model_set.onset_speed:.3g}; LWPR's initial distance metric "
        f"{model_set.training.init_D:g} on inputs scaled by their half ranges"
    )
    print(
        f"recognition ({source}): κ = {sigma:g}, c = {cv:g}, "
        f"μ = {support_weight(RecognitionConfig(), model_set):g}, causal window = "
        f"{model_set.smoothing.causal_window_s:g} s, onset speed "
        f"{model_set.online_onset_speed or model_set.onset_speed:.4g}; the paper's recognizer "
        f"τ = {tau:g} s"
    )
    logger.info("wrote %s", args.out)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from clp.recordings import read_dataset
    from clp.tuning import TuningConfig, tune

    dataset = read_dataset(args.dataset, splits=("train",))
    config = TuningConfig(
        folds=args.folds, max_decision_fraction=args.max_decision_fraction, seed=args.seed
    )
    result = tune(
        dataset, config=config, workers=args.workers, progress=lambda m: logger.info("%s", m)
    )
    if args.json:
        json.dump(result.to_dict(), sys.stdout)
        print()
        return 0
    print(
        "recognizer  window (s)  c      μ      scale     success  undecided  "
        "mean decision fraction  score (all conditions)"
    )
    for c in result.candidates:
        frac = "n/a" if c.mean_decision_fraction is None else f"{c.mean_decision_fraction:.3f}"
        mark = "  <- chosen" if c in (result.chosen, result.chosen_paper) else ""
        print(
            f"{c.recognizer:<11} {c.causal_window_s:<11g} {c.velocity_weight:<6g} "
            f"{c.support_weight:<6g} "
            f"{c.error_scale:<9g} {c.success_rate:.3f}    {c.undecided:<10d} {frac:<23} "
            f"{c.score:.3f}{mark}"
        )
    print(describe_choice(result))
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
    fraction = None
    if d is not None:
        from clp.evaluation import decision_summary, movement_fraction

        fraction = movement_fraction(rec.t, rec.wrist, model_set, d.t)
        decision = decision_summary(d, fraction)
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
        when = "" if fraction is None else f", {100 * fraction:.0f} % into the movement"
        late = " — late: after the movement's end" if fraction is not None and fraction > 1 else ""
        print(
            f"decision: {d.label} at t = {d.t:.2f} s (onset {result.onset_time:.2f} s{when}){late}"
        )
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
    condition = Condition(args.occlusion, args.occluded_fraction, args.speed, args.observe_rest)
    config = (
        RecognitionConfig.paper(threshold=args.threshold)
        if args.recognizer == "paper"
        else RecognitionConfig(threshold=args.threshold)
    )
    result = evaluate(model_set, recs, condition, config, args.workers)
    summary = result.to_dict()
    if args.json:
        json.dump(summary, sys.stdout)
        print()
        return 0
    frac = result.mean_decision_fraction
    print(
        f"n = {result.n}, success rate = {result.success_rate:.3f}, late = {result.late}, "
        f"undecided = {result.undecided}, mean decision fraction = "
        f"{'n/a' if frac is None else f'{frac:.3f}'}"
    )
    cols = summary["confusion"]["columns"]
    print("true \\ decided " + " ".join(f"{c[:6]:>6}" for c in cols))
    for lab, row in zip(result.labels, summary["confusion"]["matrix"], strict=True):
        print(f"{lab:>14} " + " ".join(f"{v:6d}" for v in row))
    return 0
