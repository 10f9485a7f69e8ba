"""The paper's experiments (§IV–VI) in one report, with the baselines side by side.

:func:`compute_report` runs every sweep (:mod:`clp.sweeps`) and returns the
numbers as a JSON-ready dict; :func:`write_report` draws the figures and
writes ``REPORT.md``, ``report.json`` and the PNGs. This is the only module
of ``clp`` that imports matplotlib (Agg backend, imported lazily).

Figures (file names in ``FIGURES``):

* Fig. 3 — an observed trajectory with every hypothesis' mental simulation,
  and the recognition signals over time of four test recordings;
* Fig. 4 — confusion at Υ = 4 with an undecided column;
* Fig. 5 — signals with 20 % of the movement occluded at the beginning,
  middle and end;
* Fig. 6 — success at Υ = 4 vs occluded percentage, three scenarios;
* Fig. 7 — the threshold (grid 1–10) with the best success vs occluded percentage;
* Fig. 8 — success vs speed multiplier for several thresholds;
* baselines — accuracy vs fraction observed, occlusion and speed sweeps for
  CLP, DMP and DTW; the §V suggestions against the plain rule.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.baselines.dmp import train_dmp
from clp.baselines.dtw import train_dtw
from clp.evaluation import (
    Condition,
    EvaluationResult,
    Trace,
    movement_bounds,
    outcomes_from_traces,
    trace,
)
from clp.learning import ModelSet
from clp.recognition import (
    RecognitionConfig,
    error_scale,
    error_time_constant,
    hypothesis_labels,
    recognition_signals,
    recognize,
    support_weight,
)
from clp.recordings import Dataset, Recording
from clp.sweeps import (
    METHODS,
    Job,
    Recognizers,
    adaptive_outcomes,
    best_threshold,
    n_traces,
    prefix_accuracy,
    run_jobs,
    seen_mask,
    success_grid,
)

Array = NDArray[np.float64]

#: Scenarios of §V, in display order.
SCENARIOS: tuple[str, ...] = ("begin", "middle", "end")
_WHERE = {"begin": "beginning", "middle": "middle", "end": "end"}

#: Every PNG the report writes.
FIGURES: tuple[str, ...] = (
    "fig3_simulation.png",
    "fig3_signals.png",
    "fig4_confusion.png",
    "fig5_occlusion_signals.png",
    "fig6_occlusion.png",
    "fig7_best_threshold.png",
    "fig8_speed.png",
    "baselines_fraction_observed.png",
    "baselines_occlusion.png",
    "baselines_speed.png",
    "suggestions.png",
)

#: The default recognizer's parts, removed one at a time (and the paper's): name → the
#: changes to :class:`~clp.recognition.RecognitionConfig`. Each keeps the model set's
#: tuned error scale (κ for ``path`` weighting, τ for ``time``).
ABLATIONS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("default (21 tempos 0.25–4×, path, velocity term)", {}),
    ("no velocity term (c = 0)", {"velocity_weight": 0.0}),
    ("no data-support term (μ = 0)", {"support_weight": 0.0}),
    ("9 tempos 0.4–2.5×", {"tempo_range": (0.4, 2.5), "tempo_count": 9}),
    ("one tempo (α = 1)", {"tempo_range": (1.0, 1.0), "tempo_count": 1}),
    ("time weighting (τ), tempo bank, positions only", {
        "weighting": "time", "velocity_weight": 0.0, "support_weight": 0.0,
    }),
    ("the paper's (one tempo, time, positions)", {
        "weighting": "time", "tempo_range": (1.0, 1.0), "tempo_count": 1, "velocity_weight": 0.0,
        "support_weight": 0.0,
    }),
)  # fmt: skip

_COLORS = {"CLP": "tab:blue", "CLP-paper": "tab:purple", "DMP": "tab:orange", "DTW": "tab:green"}


@dataclass(frozen=True)
class ReportConfig:
    """What the report sweeps; the defaults are the paper's grids."""

    threshold: float = 4.0
    """Υ of the paper's main results."""
    occluded_fractions: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
    """Fig. 6–7: fractions of the movement occluded (0 is the plain observation)."""
    speeds: tuple[float, ...] = (0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5)
    """Fig. 8: speed multipliers."""
    threshold_grid: tuple[float, ...] = tuple(np.round(np.arange(1.0, 10.01, 0.5), 2))
    """Fig. 7: thresholds searched for the best success."""
    speed_thresholds: tuple[float, ...] = (1.5, 2.0, 4.0, 6.0, 8.0)
    """Fig. 8: thresholds drawn."""
    fractions_observed: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    """Accuracy vs fraction of the movement observed."""
    onset_factors: tuple[float, ...] = (1.5, 2.0, 3.0)
    """§V suggestion 1: onset speed as multiples of the model set's online onset speed."""
    occluded_threshold: float = 2.0
    """§V suggestion 2: Υ once an occlusion is detected."""
    gap_s: float = 0.1
    """§V suggestion 2: a gap longer than this (s) counts as an occlusion."""
    test_stride: int = 1
    """Use every n-th test recording for CLP."""
    baseline_stride: int = 2
    """Use every n-th of those for the baselines (and the side-by-side CLP figures)."""
    baselines: bool = True
    """Train and run the DMP and DTW baselines."""
    ablations: bool = True
    """Run the default recognizer with each of its parts removed (:data:`ABLATIONS`)."""
    ablation_conditions: tuple[Condition, ...] = (
        Condition(),
        Condition(speed=0.5),
        Condition(speed=2.0),
        Condition("begin", 0.4),
        Condition("end", 0.4),
    )
    """The conditions of the ablation table (the tuning's; ``observe_rest`` is set from
    :attr:`observe_rest`)."""
    observe_rest: bool = False
    """Observe the rest after each movement too (a comparison; a decision after the
    movement's end then counts as late). By default every observation ends where
    its movement ends, as in §IV.B."""

    def __post_init__(self) -> None:
        if self.test_stride < 1 or self.baseline_stride < 1:
            raise ValueError("test_stride and baseline_stride must be >= 1")
        if 0.0 not in self.occluded_fractions or 1.0 not in self.speeds:
            raise ValueError("occluded_fractions must hold 0 and speeds must hold 1")
        if not self.threshold >= 1 or not self.occluded_threshold >= 1:
            raise ValueError("thresholds must be >= 1")

    @classmethod
    def quick(cls) -> ReportConfig:
        """Coarse grids on a quarter of the test split (a smoke run, not for numbers)."""
        return cls(
            occluded_fractions=(0.0, 0.4, 0.8),
            speeds=(0.5, 1.0, 2.0),
            threshold_grid=(1.0, 2.0, 4.0, 8.0),
            speed_thresholds=(2.0, 4.0),
            fractions_observed=(0.25, 0.5, 0.75, 1.0),
            onset_factors=(2.0,),
            test_stride=4,
            baseline_stride=1,
            ablation_conditions=(Condition(), Condition(speed=2.0)),
        )


def ordinal(n: int) -> str:
    """``1st``, ``2nd``, ``3rd``, ``4th``, …, ``11th``, ``21st``."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def condition_label(condition: Condition) -> str:
    """``plain``, ``speed 0.5×``, ``40 % occluded, beginning``, or both."""
    parts = []
    if condition.speed != 1.0:
        parts.append(f"speed {condition.speed:g}×")
    if condition.occlusion != "none" and condition.occluded_fraction > 0:
        pct = f"{100 * condition.occluded_fraction:g} %"
        parts.append(f"{pct} occluded, {_WHERE[condition.occlusion]}")
    return ", ".join(parts) or "plain"


def _summary(result: EvaluationResult) -> dict[str, Any]:
    return {
        "n": result.n,
        "success_rate": result.success_rate,
        "late": result.late,
        "undecided": result.undecided,
        "mean_decision_fraction": result.mean_decision_fraction,
    }


def _jobs(config: ReportConfig, model_set: ModelSet, methods: Sequence[str], subset) -> dict:
    """Named jobs: (method, kind, value) → Job."""
    base = RecognitionConfig(threshold=config.threshold)
    rest = config.observe_rest
    plain = Condition(observe_rest=rest)
    jobs: dict[tuple[str, str, float], Job] = {}
    for m in methods:
        rec = () if m == "CLP" else subset
        jobs[(m, "plain", 0.0)] = Job(m, plain, base, rec)
        for scen in SCENARIOS:
            for f in config.occluded_fractions:
                if f > 0:
                    jobs[(m, scen, f)] = Job(m, Condition(scen, f, observe_rest=rest), base, rec)
        for s in config.speeds:
            if s != 1.0:
                jobs[(m, "speed", s)] = Job(m, Condition(speed=s, observe_rest=rest), base, rec)
    onset = model_set.online_onset_speed or model_set.onset_speed
    for k in config.onset_factors:
        jobs[("CLP", "onset", k)] = Job("CLP", plain, replace(base, onset_speed=k * onset))
    if config.ablations:
        for name, changes in ABLATIONS:
            for i, cond in enumerate(config.ablation_conditions):
                jobs[("CLP", f"ablation:{name}", float(i))] = Job(
                    "CLP", replace(cond, observe_rest=rest), replace(base, **changes)
                )
    return jobs


def compute_report(
    model_set: ModelSet,
    dataset: Dataset,
    config: ReportConfig | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any], dict[tuple[str, str, float], list[Trace]]]:
    """Run every sweep; return the numbers (JSON-ready) and the traces by job name.

    Args:
        progress: called with (traces done in this step, total traces).
    """
    config = config or ReportConfig()
    t_start = time.perf_counter()
    test = list(dataset.test())[:: config.test_stride]
    if not test:
        raise ValueError(f"data set {dataset.name!r} has no test recordings")
    subset = tuple(range(0, len(test), config.baseline_stride))
    labels = hypothesis_labels(model_set.actions, model_set.objects)
    dmp = dtw = None
    if config.baselines:
        train = dataset.train()
        dmp, dtw = train_dmp(model_set, train), train_dtw(model_set, train)
    recognizers = Recognizers(model_set, dmp, dtw)
    methods = recognizers.available()
    jobs = _jobs(config, model_set, methods, subset)
    total = n_traces(list(jobs.values()), len(test))
    done = [0]

    def step(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(n, total)

    bounds = [movement_bounds(r.t, r.wrist, model_set) for r in test]
    bounds_of = {r.name: b for r, b in zip(test, bounds, strict=True)}
    runs = run_jobs(recognizers, test, list(jobs.values()), workers, step, bounds=bounds)
    traces = dict(zip(jobs, runs, strict=True))
    # The CLP traces restricted to the baselines' recordings, for side-by-side numbers.
    pos = {name: i for i, name in enumerate(r.name for r in test)}
    sub_names = {test[i].name for i in subset}

    def on_subset(key: tuple[str, str, float]) -> list[Trace]:
        trs = traces[key]
        return [tr for tr in trs if tr.name in sub_names] if key[0] == "CLP" else trs

    def occl(m: str, scen: str, f: float) -> tuple[str, str, float]:
        return (m, "plain", 0.0) if f == 0 else (m, scen, f)

    def spd(m: str, s: float) -> tuple[str, str, float]:
        return (m, "plain", 0.0) if s == 1.0 else (m, "speed", s)

    u = config.threshold
    plain = outcomes_from_traces(traces[("CLP", "plain", 0.0)], labels, u)
    out: dict[str, Any] = {
        "dataset": dataset.name,
        "model_set": model_set.dataset_name,
        "recognition": {
            "error_path_constant": error_scale(RecognitionConfig(), model_set)[0],
            "velocity_weight": error_scale(RecognitionConfig(), model_set)[1],
            "support_weight": support_weight(RecognitionConfig(), model_set),
            "error_time_constant": error_time_constant(RecognitionConfig(), model_set),
            "causal_window_s": model_set.smoothing.causal_window_s,
            "online_onset_speed": model_set.online_onset_speed or model_set.onset_speed,
            "tuned_on": None if model_set.tuning is None else model_set.tuning.get("split"),
        },
        "labels": labels,
        "methods": list(methods),
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()},
        "n_test": len(test),
        "n_baseline": len(subset),
        "baseline_recordings": [test[i].name for i in subset],
        "clp": plain.to_dict()
        | {
            "forced": _summary(outcomes_from_traces(traces[("CLP", "plain", 0.0)], labels, u, True))
        },
    }
    side: dict[str, Any] = {}
    for m in methods:
        trs = on_subset((m, "plain", 0.0))
        side[m] = {
            "plain": _summary(outcomes_from_traces(trs, labels, u)),
            "forced": _summary(outcomes_from_traces(trs, labels, u, force=True)),
            "confusion": outcomes_from_traces(trs, labels, u).to_dict()["confusion"]["matrix"],
            "threshold_grid": success_grid(trs, labels, config.threshold_grid).tolist(),
        }
    out["side_by_side"] = side
    out["threshold_grid"] = list(config.threshold_grid)
    out["fractions_observed"] = {
        "fractions": list(config.fractions_observed),
        "chance": 1.0 / len(labels),
        **{
            m: prefix_accuracy(on_subset((m, "plain", 0.0)), labels, config.fractions_observed)
            .round(4)
            .tolist()
            for m in methods
        },
        "CLP_all": prefix_accuracy(traces[("CLP", "plain", 0.0)], labels, config.fractions_observed)
        .round(4)
        .tolist(),
    }
    # Occlusion (Fig. 6, 7) and the suggestions under occlusion.
    occ: dict[str, Any] = {"fractions": list(config.occluded_fractions)}
    for scen in SCENARIOS:
        entry: dict[str, Any] = {}
        best_u, best_s, adaptive, forced = [], [], [], []
        for f in config.occluded_fractions:
            trs = traces[occl("CLP", scen, f)]
            grid = success_grid(trs, labels, config.threshold_grid)
            bu, bs = best_threshold(config.threshold_grid, grid)
            best_u.append(bu)
            best_s.append(bs)
            cond = Condition(scen, f, observe_rest=config.observe_rest)
            seen = [
                seen_mask(test[pos[tr.name]], model_set, cond, bounds_of[tr.name]) for tr in trs
            ]
            adaptive.append(
                _summary(
                    adaptive_outcomes(trs, seen, labels, u, config.occluded_threshold, config.gap_s)
                )
            )
            forced.append(_summary(outcomes_from_traces(trs, labels, u, force=True)))
        entry["CLP_all"] = [
            _summary(outcomes_from_traces(traces[occl("CLP", scen, f)], labels, u))
            for f in config.occluded_fractions
        ]
        entry["best_threshold"] = best_u
        entry["best_success"] = best_s
        entry["adaptive"] = adaptive
        entry["forced"] = forced
        for m in methods:
            entry[m] = [
                _summary(outcomes_from_traces(on_subset(occl(m, scen, f)), labels, u))
                for f in config.occluded_fractions
            ]
        occ[scen] = entry
    out["occlusion"] = occ
    # Speed (Fig. 8).
    sp: dict[str, Any] = {"speeds": list(config.speeds), "thresholds": {}}
    for th in config.speed_thresholds:
        sp["thresholds"][str(th)] = [
            outcomes_from_traces(traces[spd("CLP", s)], labels, th).success_rate
            for s in config.speeds
        ]
    sp["forced"] = [
        _summary(outcomes_from_traces(traces[spd("CLP", s)], labels, u, True))
        for s in config.speeds
    ]
    sp["best_threshold"] = [
        best_threshold(
            config.threshold_grid,
            success_grid(traces[spd("CLP", s)], labels, config.threshold_grid),
        )
        for s in config.speeds
    ]
    for m in methods:
        sp[m] = [
            _summary(outcomes_from_traces(on_subset(spd(m, s)), labels, u)) for s in config.speeds
        ]
    out["speed"] = sp
    # §V suggestion 1: a higher onset speed.
    onset = model_set.online_onset_speed or model_set.onset_speed
    rows = [{"factor": 1.0, "onset_speed": onset, **_summary(plain)}]
    for k in config.onset_factors:
        res = outcomes_from_traces(traces[("CLP", "onset", k)], labels, u)
        rows.append({"factor": k, "onset_speed": k * onset, **_summary(res)})
    out["onset"] = rows
    if config.ablations:
        out["ablations"] = {
            "conditions": [condition_label(c) for c in config.ablation_conditions],
            "rows": [
                {
                    "name": name,
                    "changes": {k: list(v) if isinstance(v, tuple) else v for k, v in ch.items()},
                    "results": [
                        _summary(
                            outcomes_from_traces(
                                traces[("CLP", f"ablation:{name}", float(i))], labels, u
                            )
                        )
                        for i in range(len(config.ablation_conditions))
                    ],
                }
                for name, ch in ABLATIONS
            ],
        }
    out["compute_s"] = time.perf_counter() - t_start
    return out, traces


# ---------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _signals(tr: Trace) -> Array:
    return np.array([recognition_signals(e) for e in tr.errors])


def _pick_examples(traces: Sequence[Trace], labels: Sequence[str], n: int = 4) -> list[Trace]:
    """Recordings for Fig. 3: correct at the end, some wrong early (as the paper's 3c–d)."""
    early_wrong: list[Trace] = []
    clean: list[Trace] = []
    for tr in traces:
        if tr.errors.shape[0] == 0 or labels[int(np.argmin(tr.errors[-1]))] != tr.true_label:
            continue
        k = int(np.searchsorted(tr.t, tr.onset + 0.3 * (tr.end - tr.onset)))
        row = tr.errors[min(k, len(tr.t) - 1)]
        wrong = np.ptp(row) > 0 and labels[int(np.argmin(row))] != tr.true_label
        (early_wrong if wrong else clean).append(tr)
    picked: list[Trace] = []
    seen_labels: set[str] = set()
    for pool, want in ((clean, n - n // 2), (early_wrong, n // 2)):
        for tr in pool:
            if len([p for p in picked if p in pool]) >= want:
                break
            if tr.true_label not in seen_labels:
                picked.append(tr)
                seen_labels.add(tr.true_label)
    rest = [tr for tr in [*clean, *early_wrong] if tr not in picked]
    return (picked + rest)[:n] if len(picked) < n else picked


def _plot_signals(ax, tr: Trace, labels: Sequence[str], threshold: float, seen=None) -> None:
    sig = _signals(tr)
    for i, lab in enumerate(labels):
        ax.plot(tr.t, sig[:, i], lw=2.2 if lab == tr.true_label else 1.0, label=lab)
    k, t_dec = tr.decision(threshold)
    ax.axvspan(tr.onset, tr.end, color="0.92", zorder=0, label="movement")
    if seen is not None:
        hidden = ~seen
        if hidden.any():
            ax.fill_between(
                tr.t, 0, 1, where=hidden, color="tab:red", alpha=0.15, step="mid", label="occluded"
            )
    if t_dec is not None and k is not None:
        ax.axvline(t_dec, color="k", ls="--", lw=1, label=f"decision {labels[k]}")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("recognition signal rs")
    ax.set_title(f"{tr.name} (true {tr.true_label})", fontsize=9)


def _fig3(out: Path, model_set: ModelSet, test, traces, labels, threshold) -> list[str]:
    plt = _plt()
    examples = _pick_examples(traces, labels)
    by_name = {r.name: r for r in test}
    rec = by_name[examples[0].name]
    objects = {o: rec.object_position(o) for o in model_set.objects}
    res = recognize(model_set, rec.t, rec.wrist, objects, RecognitionConfig(threshold=threshold))
    views = [(0, 1), (1, 2)] if model_set.dims == 3 else [(0, 1)]
    axis = "xyz"
    fig, axes = plt.subplots(1, len(views), figsize=(5.5 * len(views), 4.8), squeeze=False)
    for ax, (a, b) in zip(axes[0], views, strict=True):
        for i, lab in enumerate(res.labels):
            r = res.rollouts[:, i]
            ax.plot(r[:, a], r[:, b], lw=2 if lab == rec.label else 1, label=f"simulated {lab}")
        ax.plot(rec.wrist[:, a], rec.wrist[:, b], "k.", ms=2, label="observed")
        for o, p in objects.items():
            ax.plot(p[a], p[b], "ks", ms=7, mfc="none")
            ax.annotate(o, (p[a], p[b]), textcoords="offset points", xytext=(5, 5))
        ax.set_xlabel(f"{axis[a]} (m)")
        ax.set_ylabel(f"{axis[b]} (m)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Fig. 3a: observed {rec.label} and the mental simulation of every hypothesis")
    fig.tight_layout()
    fig.savefig(out / "fig3_simulation.png", dpi=90)
    plt.close(fig)

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), squeeze=False)
    for ax, tr in zip(axes.flat, examples, strict=False):
        _plot_signals(ax, tr, labels, threshold)
    axes[0][0].legend(fontsize=7, ncol=2)
    fig.suptitle(f"Fig. 3b–e: recognition signals of four test recordings (Υ = {threshold:g})")
    fig.tight_layout()
    fig.savefig(out / "fig3_signals.png", dpi=90)
    plt.close(fig)
    return [tr.name for tr in examples]


def _fig4(out: Path, summary: dict, labels: Sequence[str]) -> None:
    plt = _plt()
    mat = np.array(summary["confusion"]["matrix"])
    cols = [*labels, "late", "undecided"]
    fig, ax = plt.subplots(figsize=(8, 6))
    im = ax.imshow(mat, cmap="Blues")
    for i in range(mat.shape[0]):
        for j in range(mat.shape[1]):
            if mat[i, j]:
                color = "w" if mat[i, j] > mat.max() / 2 else "k"
                ax.text(j, i, str(int(mat[i, j])), ha="center", va="center", color=color)
    ax.set_xticks(range(len(cols)), cols, rotation=45)
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("decided")
    ax.set_ylabel("true")
    fig.colorbar(im, ax=ax, label="recordings")
    mdf = summary["mean_decision_fraction"]
    ax.set_title(
        f"Fig. 4: CLP confusion at Υ = 4 — success {summary['success_rate']:.1%}, "
        f"mean decision fraction {mdf if mdf is None else round(mdf, 3)}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out / "fig4_confusion.png", dpi=90)
    plt.close(fig)


def _fig5(out: Path, model_set: ModelSet, rec: Recording, labels, threshold) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharey=True)
    config = RecognitionConfig(threshold=threshold)
    for ax, scen in zip(axes, SCENARIOS, strict=True):
        cond = Condition(scen, 0.2)
        tr = trace(model_set, rec, cond, config)
        _plot_signals(ax, tr, labels, threshold, seen_mask(rec, model_set, cond))
        ax.set_title(f"20% occluded at the {_WHERE[scen]}: {rec.name}", fontsize=9)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("Fig. 5: recognition signals with 20% of the movement occluded")
    fig.tight_layout()
    fig.savefig(out / "fig5_occlusion_signals.png", dpi=90)
    plt.close(fig)


def _success(rows: Sequence[dict]) -> list[float]:
    return [r["success_rate"] for r in rows]


def _fig6_7(out: Path, rep: dict) -> None:
    plt = _plt()
    occ = rep["occlusion"]
    pct = 100 * np.array(occ["fractions"])
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for scen in SCENARIOS:
        ax.plot(pct, _success(occ[scen]["CLP_all"]), "o-", label=f"occluded at the {_WHERE[scen]}")
    ax.set_xlabel("occluded part of the movement (%)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"Fig. 6: CLP success vs occlusion (Υ = {rep['config']['threshold']:g})")
    fig.tight_layout()
    fig.savefig(out / "fig6_occlusion.png", dpi=90)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for scen in SCENARIOS:
        axes[0].plot(pct, occ[scen]["best_threshold"], "o-", label=_WHERE[scen])
        axes[1].plot(pct, occ[scen]["best_success"], "o-", label=_WHERE[scen])
    axes[0].set_ylabel("best threshold Υ (smallest on ties)")
    axes[1].set_ylabel("success rate at the best Υ")
    axes[1].set_ylim(0, 1.02)
    for ax in axes:
        ax.set_xlabel("occluded part of the movement (%)")
        ax.grid(alpha=0.3)
        ax.legend(title="occluded at the")
    grid = rep["threshold_grid"]
    fig.suptitle(f"Fig. 7: thresholds that give the best success (grid {grid[0]:g}–{grid[-1]:g})")
    fig.tight_layout()
    fig.savefig(out / "fig7_best_threshold.png", dpi=90)
    plt.close(fig)


def _fig8(out: Path, rep: dict) -> None:
    plt = _plt()
    sp = rep["speed"]
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for th, succ in sp["thresholds"].items():
        ax.plot(sp["speeds"], succ, "o-", label=f"Υ = {float(th):g}")
    ax.set_xlabel("speed multiplier M")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Fig. 8: CLP success vs speed")
    fig.tight_layout()
    fig.savefig(out / "fig8_speed.png", dpi=90)
    plt.close(fig)


def _fig_baselines(out: Path, rep: dict) -> None:
    plt = _plt()
    methods = rep["methods"]
    fo = rep["fractions_observed"]
    n = rep["n_baseline"]
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for m in methods:
        ax.plot(100 * np.array(fo["fractions"]), fo[m], "o-", color=_COLORS[m], label=m)
    ax.axhline(fo["chance"], color="0.5", ls=":", label="chance")
    ax.set_xlabel("part of the movement observed (%)")
    ax.set_ylabel("accuracy of the best hypothesis")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"Accuracy vs fraction observed (n = {n}, no threshold)")
    fig.tight_layout()
    fig.savefig(out / "baselines_fraction_observed.png", dpi=90)
    plt.close(fig)

    occ = rep["occlusion"]
    pct = 100 * np.array(occ["fractions"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharey=True)
    for ax, scen in zip(axes, SCENARIOS, strict=True):
        for m in methods:
            ax.plot(pct, _success(occ[scen][m]), "o-", color=_COLORS[m], label=m)
        ax.set_title(f"occluded at the {_WHERE[scen]}")
        ax.set_xlabel("occluded part of the movement (%)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"success rate (Υ = {rep['config']['threshold']:g})")
    axes[0].set_ylim(0, 1.02)
    axes[0].legend()
    fig.suptitle(f"Occlusion: CLP vs baselines (n = {n})")
    fig.tight_layout()
    fig.savefig(out / "baselines_occlusion.png", dpi=90)
    plt.close(fig)

    sp = rep["speed"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for m in methods:
        axes[0].plot(sp["speeds"], _success(sp[m]), "o-", color=_COLORS[m], label=m)
        fr = [r["mean_decision_fraction"] for r in sp[m]]
        axes[1].plot(sp["speeds"], [np.nan if v is None else v for v in fr], "o-", color=_COLORS[m])
    axes[0].set_ylabel(f"success rate (Υ = {rep['config']['threshold']:g})")
    axes[0].set_ylim(0, 1.02)
    axes[1].set_ylabel("mean decision fraction")
    for ax in axes:
        ax.set_xlabel("speed multiplier M")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"Speed: CLP vs baselines (n = {n})")
    fig.tight_layout()
    fig.savefig(out / "baselines_speed.png", dpi=90)
    plt.close(fig)


def _fig_suggestions(out: Path, rep: dict) -> None:
    plt = _plt()
    occ = rep["occlusion"]
    cfg = rep["config"]
    pct = 100 * np.array(occ["fractions"])
    fig, axes = plt.subplots(1, 4, figsize=(17, 4))
    for ax, scen in zip(axes[:3], SCENARIOS, strict=True):
        ax.plot(pct, _success(occ[scen]["CLP_all"]), "o-", label=f"plain, Υ = {cfg['threshold']:g}")
        ax.plot(
            pct,
            _success(occ[scen]["adaptive"]),
            "s--",
            label=f"adaptive: Υ = {cfg['occluded_threshold']:g} after a gap > "
            f"{1000 * cfg['gap_s']:g} ms",
        )
        ax.plot(pct, _success(occ[scen]["forced"]), "^:", label="forced decision at the end")
        ax.plot(
            pct, occ[scen]["best_success"], color="0.6", lw=1, label="best Υ per point (oracle)"
        )
        ax.set_title(f"occluded at the {_WHERE[scen]}")
        ax.set_xlabel("occluded part of the movement (%)")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CLP success rate")
    axes[0].legend(fontsize=7)
    sp = rep["speed"]
    ax = axes[3]
    ax.plot(sp["speeds"], sp["thresholds"].get(str(cfg["threshold"]), []), "o-", label="plain")
    ax.plot(sp["speeds"], _success(sp["forced"]), "^:", label="forced decision at the end")
    ax.set_xlabel("speed multiplier M")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("speed")
    fig.suptitle("§V suggestions 2 and 3 against the plain rule (CLP)")
    fig.tight_layout()
    fig.savefig(out / "suggestions.png", dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------- markdown


def _f(v: float | None, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _row(cells: Sequence[object]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header: Sequence[object], rows: Sequence[Sequence[object]]) -> list[str]:
    return [_row(header), _row(["---"] * len(header)), *(_row(r) for r in rows)]


def _ablation_lines(rep: dict) -> list[str]:
    """The ablation table (empty when the report ran without ablations)."""
    abl = rep.get("ablations")
    if not abl:
        return []
    lines = [
        "",
        "## Ablations: the default recognizer's parts",
        "",
        f"CLP at Υ = {rep['config']['threshold']:g} on all {rep['n_test']} test recordings, "
        "the same models, onset rule and tuned error scale (κ for path weighting, τ for "
        "time weighting); each row removes or changes one part of the default. Each cell: "
        "success / mean decision fraction (undecided).",
        "",
    ]

    def cell(r: dict) -> str:
        return f"{_f(r['success_rate'])} / {_f(r['mean_decision_fraction'], 2)} ({r['undecided']})"

    rows = [[row["name"], *(cell(r) for r in row["results"])] for row in abl["rows"]]
    return lines + _table(["recognizer", *abl["conditions"]], rows)


def report_markdown(rep: dict, command: str = "") -> str:
    """REPORT.md for the numbers of :func:`compute_report`."""
    labels = rep["labels"]
    u = rep["config"]["threshold"]
    methods = rep["methods"]
    clp = rep["clp"]
    lines = [
        f"# CLP reproduction report: `{rep['dataset']}`",
        "",
        f"Model set trained on `{rep['model_set']}`; {rep['n_test']} test recordings for CLP, "
        f"{rep['n_baseline']} of them (every {ordinal(rep['config']['baseline_stride'])}) for the "
        f"side-by-side comparisons with the baselines. Computed in {rep['compute_s']:.0f} s"
        f" (whole command {rep.get('total_s', rep['compute_s']):.0f} s).",
        "",
    ]
    if command:
        lines += ["```sh", command, "```", ""]
    rc = rep.get("recognition", {})
    if rep["config"].get("observe_rest"):
        protocol = (
            "**Not the paper's protocol**: every observation includes the rest after the "
            "movement; a decision after the movement's end is counted as *late*, not as a "
            "success."
        )
    else:
        protocol = (
            "Protocol (§IV.B): every observation ends where its movement ends (the speed "
            "rule of training), so a decision must come before the end of the reach; "
            "'undecided' includes every recording not decided by then."
        )
    lines += [protocol, ""]
    if rc:
        source = (
            "chosen by cross-validation on the training split (`clp tune`)"
            if rc.get("tuned_on") == "train"
            else "the library defaults (not tuned for this model set)"
        )
        lines += [
            f"Recognition defaults, {source}: causal window {rc['causal_window_s']:g} s, onset "
            f"speed {rc['online_onset_speed']:.4g}; CLP (the default recognizer: a bank of "
            f"tempos 0.25–4×, errors along the path) κ = {rc.get('error_path_constant', 0):g}, "
            f"velocity weight c = {rc.get('velocity_weight', 0):g}, data-support weight "
            f"μ = {rc.get('support_weight', 0):g}; CLP-paper (positions at "
            f"equal time stamps, errors over time, eq. 11) and the baselines τ = "
            f"{rc['error_time_constant']:g} s.",
            "",
        ]
    lines += [
        "## §IV Recognition (Fig. 3, Fig. 4)",
        "",
        "![Fig. 3a](fig3_simulation.png)",
        "",
        "![Fig. 3b–e](fig3_signals.png)",
        "",
        f"At Υ = {u:g}: success **{clp['success_rate']:.3f}**, late {clp.get('late', 0)}, "
        f"undecided {clp['undecided']}, "
        f"mean decision fraction **{_f(clp['mean_decision_fraction'])}** (paper: 0.85 before "
        "half of the movement on average).",
        "",
        "![Fig. 4](fig4_confusion.png)",
        "",
    ]
    cols = [*labels, "late", "und."]
    lines += _table(
        ["true \\ decided", *cols],
        [
            [lab, *map(int, row)]
            for lab, row in zip(labels, clp["confusion"]["matrix"], strict=True)
        ],
    )
    lines += ["", "## CLP against the baselines", ""]
    lines += [
        "CLP: the default recognizer (a bank of tempos, errors along the observed path with a "
        "relative velocity term). CLP-paper: the paper's (positions at equal time stamps, "
        "errors over time, eq. 11). DMP: one phase DMP per action (§II.A, eq. 1–4, with "
        "amplitude scaling (g − x0) and temporal scaling), given the true movement start t0 "
        "and, as duration, the action's mean training duration; it simulates from the first "
        "causal estimate at or after t0. DTW: nearest neighbour of the observed prefix among "
        "the training demonstrations (open-begin, open-end DTW), from the CLP's causal onset. "
        "Neither baseline stamps an error before the CLP's causal onset sample. The baselines "
        "and CLP-paper share the errors' time normalisation τ (tuned for CLP-paper) and the Υ "
        "rule; their error scales differ, so the threshold-free accuracy vs fraction observed "
        "below is the fairer comparison.",
        "",
    ]
    side = rep["side_by_side"]
    lines += _table(
        [
            "method",
            "n",
            "success",
            "late",
            "undecided",
            "mean decision fraction",
            "success, forced",
        ],
        [
            [
                m,
                side[m]["plain"]["n"],
                _f(side[m]["plain"]["success_rate"]),
                side[m]["plain"].get("late", 0),
                side[m]["plain"]["undecided"],
                _f(side[m]["plain"]["mean_decision_fraction"]),
                _f(side[m]["forced"]["success_rate"]),
            ]
            for m in methods
        ],
    )
    fo = rep["fractions_observed"]
    lines += [
        "",
        "Accuracy of the best hypothesis after the first p of the movement (no threshold):",
        "",
        "![fraction observed](baselines_fraction_observed.png)",
        "",
    ]
    lines += _table(
        ["method", *(f"{round(100 * p)}%" for p in fo["fractions"])],
        [[m, *(_f(v, 2) for v in fo[m])] for m in methods],
    )
    lines += ["", "Success over the threshold grid:", ""]
    grid = rep["threshold_grid"]
    lines += _table(
        ["method", *(f"Υ={g:g}" for g in grid)],
        [[m, *(_f(v, 2) for v in side[m]["threshold_grid"])] for m in methods],
    )
    occ = rep["occlusion"]
    pct = [f"{round(100 * f)}%" for f in occ["fractions"]]
    lines += [
        "",
        "## §V Occlusion (Fig. 5, 6, 7)",
        "",
        "![Fig. 5](fig5_occlusion_signals.png)",
        "",
        "![Fig. 6](fig6_occlusion.png)",
        "",
        "![Fig. 7](fig7_best_threshold.png)",
        "",
        f"CLP success at Υ = {u:g} (all {rep['n_test']} test recordings), and the best Υ:",
        "",
    ]
    rows = []
    for scen in SCENARIOS:
        rows.append([f"{scen}: success", *(_f(v, 2) for v in _success(occ[scen]["CLP_all"]))])
        rows.append([f"{scen}: undecided", *(r["undecided"] for r in occ[scen]["CLP_all"])])
        rows.append([f"{scen}: late", *(r.get("late", 0) for r in occ[scen]["CLP_all"])])
        rows.append([f"{scen}: best Υ", *(f"{v:g}" for v in occ[scen]["best_threshold"])])
        rows.append([f"{scen}: best success", *(_f(v, 2) for v in occ[scen]["best_success"])])
    lines += _table(["occluded", *pct], rows)
    lines += [
        "",
        "Side by side (success at Υ = 4):",
        "",
        "![occlusion](baselines_occlusion.png)",
        "",
    ]
    rows = []
    for scen in SCENARIOS:
        for m in methods:
            rows.append([f"{scen}: {m}", *(_f(v, 2) for v in _success(occ[scen][m]))])
    lines += _table(["occluded", *pct], rows)
    sp = rep["speed"]
    lines += [
        "",
        "## §VI Speed (Fig. 8)",
        "",
        "![Fig. 8](fig8_speed.png)",
        "",
    ]
    rows = [
        [f"CLP Υ={float(th):g}", *(_f(v, 2) for v in succ)] for th, succ in sp["thresholds"].items()
    ]
    rows.append(["CLP best Υ", *(f"{b[0]:g}" for b in sp["best_threshold"])])
    lines += _table(["M", *(f"{s:g}" for s in sp["speeds"])], rows)
    lines += ["", "Side by side (Υ = 4):", "", "![speed](baselines_speed.png)", ""]
    rows = []
    for m in methods:
        rows.append([f"{m}: success", *(_f(v, 2) for v in _success(sp[m]))])
        rows.append(
            [f"{m}: decision fraction", *(_f(r["mean_decision_fraction"], 2) for r in sp[m])]
        )
        rows.append([f"{m}: undecided", *(r["undecided"] for r in sp[m])])
        rows.append([f"{m}: late", *(r.get("late", 0) for r in sp[m])])
    lines += _table(["M", *(f"{s:g}" for s in sp["speeds"])], rows)
    lines += _ablation_lines(rep)
    cfg = rep["config"]
    lines += [
        "",
        "## The §V suggestions, measured",
        "",
        "![suggestions](suggestions.png)",
        "",
        "1. A higher speed threshold to start the observation "
        "(`RecognitionConfig.onset_speed`), no occlusion:",
        "",
    ]
    lines += _table(
        ["onset speed (m/s)", "× default", "success", "undecided", "mean decision fraction"],
        [
            [
                _f(r["onset_speed"], 4),
                f"{r['factor']:g}",
                _f(r["success_rate"]),
                r["undecided"],
                _f(r["mean_decision_fraction"]),
            ]
            for r in rep["onset"]
        ],
    )
    lines += [
        "",
        f"2. Adaptive threshold: Υ = {cfg['occluded_threshold']:g} from the moment the hand "
        f"has been missed for more than {1000 * cfg['gap_s']:g} ms (then for the rest of the "
        f"observation), else Υ = {u:g}.",
        "3. Forced decision: the best hypothesis at the end of the observation when undecided.",
        "",
    ]
    rows = []
    for scen in SCENARIOS:
        rows.append([f"{scen}: plain", *(_f(v, 2) for v in _success(occ[scen]["CLP_all"]))])
        rows.append([f"{scen}: adaptive", *(_f(v, 2) for v in _success(occ[scen]["adaptive"]))])
        rows.append([f"{scen}: forced", *(_f(v, 2) for v in _success(occ[scen]["forced"]))])
    lines += _table(["occluded", *pct], rows)
    lines += [
        "",
        "Forced decision under speed changes: "
        + ", ".join(
            f"M={s:g}: {_f(r['success_rate'], 2)}"
            for s, r in zip(sp["speeds"], sp["forced"], strict=True)
        )
        + ".",
        "",
    ]
    return "\n".join(lines)


def write_report(
    model_set: ModelSet,
    dataset: Dataset,
    out_dir: str | Path,
    config: ReportConfig | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Compute the report and write REPORT.md, report.json and every figure to ``out_dir``."""
    t0 = time.perf_counter()
    config = config or ReportConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep, traces = compute_report(model_set, dataset, config, workers, progress)
    labels = rep["labels"]
    test = list(dataset.test())[:: config.test_stride]
    plain = traces[("CLP", "plain", 0.0)]
    rep["fig3_recordings"] = _fig3(out, model_set, test, plain, labels, config.threshold)
    _fig4(out, rep["clp"], labels)
    fig5 = next((r for r in test if r.name == rep["fig3_recordings"][0]), test[0])
    _fig5(out, model_set, fig5, labels, config.threshold)
    _fig6_7(out, rep)
    _fig8(out, rep)
    _fig_baselines(out, rep)
    _fig_suggestions(out, rep)
    rep["total_s"] = time.perf_counter() - t0
    (out / "report.json").write_text(json.dumps(rep, indent=1) + "\n")
    (out / "REPORT.md").write_text(report_markdown(rep, command))
    return rep


# ---------------------------------------------------------------- LASA

#: Every PNG the LASA benchmark writes.
LASA_FIGURES: tuple[str, ...] = ("lasa_accuracy.png", "lasa_rollouts.png", "lasa_generation.png")


def _fig_lasa(out: Path, rep: dict, demos: Sequence[Any], reproductions: dict) -> None:
    plt = _plt()
    rec = rep["recognition"]
    pct = 100 * np.array(rep["config"]["fractions_observed"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (key, title, n_classes) in zip(
        axes,
        (("single", "26 single-pattern shapes", 26), ("all", "all 30 shapes", 30)),
        strict=True,
    ):
        for m in METHODS:
            if m in rec[key]:
                ax.plot(pct, rec[key][m]["accuracy"], "o-", color=_COLORS[m], label=m)
        ax.axhline(1 / n_classes, color="0.5", ls=":", label="chance")
        ax.set_title(f"{title} (n = {rec[key]['CLP']['n']})")
        ax.set_xlabel("part of the movement observed (%)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("accuracy of the best hypothesis")
    axes[0].set_ylim(0, 1.02)
    axes[0].legend()
    fig.suptitle("LASA, leave-one-out: recognition vs fraction observed")
    fig.tight_layout()
    fig.savefig(out / "lasa_accuracy.png", dpi=90)
    plt.close(fig)

    shapes = [s for s in rep["example_shapes"] if s in reproductions.get("CLP", {})]
    cols = 3
    nrows = max(1, -(-len(shapes) // cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.9 * nrows), squeeze=False)
    for ax, shape in zip(axes.flat, shapes, strict=False):
        for i, d in enumerate(d for d in demos if d.shape == shape):
            ax.plot(
                d.pos[:, 0], d.pos[:, 1], "k-", lw=0.8, label="demonstrations" if i == 0 else None
            )
            ax.plot(d.pos[0, 0], d.pos[0, 1], "kx", ms=5)
        for m, style in (("CLP", "-"), ("DMP", "--")):
            for i, x in enumerate(reproductions.get(m, {}).get(shape, {}).values()):
                ax.plot(
                    1000 * x[:, 0],
                    1000 * x[:, 1],
                    style,
                    color=_COLORS[m],
                    lw=1.1,
                    label=f"{m} (held out)" if i == 0 else None,
                )
        ax.plot(0, 0, "k*", ms=10)
        ax.set_title(shape)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    for ax in list(axes.flat)[len(shapes) :]:
        ax.axis("off")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("LASA: rollouts from each held-out demonstration's start (model without it)")
    fig.tight_layout()
    fig.savefig(out / "lasa_rollouts.png", dpi=65)
    plt.close(fig)

    per = rep["generation_per_shape"]
    names = [s for s in rep["shapes"] if s in per]
    fig, ax = plt.subplots(figsize=(13, 4.2))
    xs = np.arange(len(names))
    for j, m in enumerate(("CLP", "DMP")):
        vals = [per[s][m]["dtwd_per_sample_mean"] for s in names]
        ax.bar(xs + (j - 0.5) * 0.4, vals, 0.4, color=_COLORS[m], label=m)
    ax.set_xticks(xs, names, rotation=70, fontsize=8)
    ax.set_ylabel("DTW distance per sample (mm)")
    ax.set_title("LASA: held-out generation error per shape (mean over folds)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "lasa_generation.png", dpi=80)
    plt.close(fig)


def lasa_markdown(rep: dict, command: str = "") -> str:
    """LASA.md for the numbers of :func:`clp.lasa.run_benchmark`."""
    cfg = rep["config"]
    rec = rep["recognition"]
    samples = (
        "all 1000 samples"
        if cfg["stride"] == 1
        else f"every {ordinal(cfg['stride'])} of the 1000 samples"
    )
    folds = (
        f"Leave-one-out over folds {cfg['folds']} (6 demonstrations per shape trained, the 7th "
        f"tested), {samples}"
    )
    setups = cfg.get("folds_setup") or {}
    if cfg.get("training", "hand-set") == "hand-set" or not setups:
        setup = (
            f"CLP hand-set (`clp.lasa.lasa_training_config`): K = {cfg['K']:g} /s², "
            f"D = {cfg['D']:g} /s, onset speed {cfg['onset_speed']:g} m/s"
        )
    else:
        setup = (
            f"CLP learned as `clp train` learns it, nothing set for LASA: {cfg['training']} "
            "on the fold's training split (below)"
        )
    total = rep["times"]["total"]
    lines = ["# LASA handwriting benchmark", "", f"{folds}, {setup}. {total:.0f} s.", ""]
    if command:
        lines += ["```sh", command, "```", ""]
    if cfg.get("training", "hand-set") != "hand-set" and setups:
        keys = (
            "time_scale",
            "K",
            "D",
            "onset_speed",
            "causal_window_s",
            "kappa",
            "velocity_weight",
            "support_weight",
            "tau",
        )
        header = ["fold", "time scale", "K /s²", "D /s", "onset m/s", "window s", "κ", "c", "μ"]
        rows = [
            [k, *("—" if v.get(key) is None else f"{v[key]:.4g}" for key in keys)]
            for k, v in setups.items()
        ]
        lines += _table([*header, "τ s"], rows)
        lines += [""]
    lines += ["## Recognition", "", "![accuracy](lasa_accuracy.png)", ""]
    pct = [f"{round(100 * p)}%" for p in cfg["fractions_observed"]]
    for key, title in (("single", "26 single-pattern shapes"), ("all", "all 30 shapes")):
        lines += [f"Accuracy of the best hypothesis after p of the movement, {title}:", ""]
        lines += _table(
            ["method", *pct, f"success at Υ={cfg['threshold']:g}", "decision fraction"],
            [
                [
                    m,
                    *(_f(v, 2) for v in r["accuracy"]),
                    _f(r["success_rate"], 2),
                    _f(r["mean_decision_fraction"], 2),
                ]
                for m, r in rec[key].items()
            ],
        )
        lines += [""]
    lines += [
        "## Generation",
        "",
        "![rollouts](lasa_rollouts.png)",
        "",
        "DTW distance (DTWD, mm: the sum over the demonstration's samples, and per sample) "
        "and swept error area (SEA, mm²) between each demonstration and the rollout from its "
        "start at the demonstration's time stamps, mean (median):",
        "",
    ]
    rows = []
    for split, title in (
        ("held_out", "held-out demonstration"),
        ("training", "training demonstrations"),
    ):
        for m, g in rep["generation"].get(split, {}).items():
            rows.append(
                [
                    title,
                    m,
                    g["n"],
                    f"{g['dtwd_per_sample_mean']:.2f} ({g['dtwd_per_sample_median']:.2f})",
                    f"{g['dtwd_mean']:.0f} ({g['dtwd_median']:.0f})",
                    f"{g['sea_mean']:.0f} ({g['sea_median']:.0f})",
                ]
            )
    lines += _table(["demonstrations", "method", "n", "DTWD / sample", "DTWD", "SEA"], rows)
    lines += ["", "![per shape](lasa_generation.png)", ""]
    return "\n".join(lines)


def write_lasa_report(
    out_dir: str | Path,
    rep: dict,
    demos: Sequence[Any],
    reproductions: dict,
    example_shapes: Sequence[str],
    command: str = "",
) -> None:
    """Write LASA.md, lasa.json and the LASA figures to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = rep | {"example_shapes": list(example_shapes)}
    _fig_lasa(out, rep, demos, reproductions)
    (out / "lasa.json").write_text(json.dumps(rep, indent=1) + "\n")
    (out / "LASA.md").write_text(lasa_markdown(rep, command))
