"""The GUI panel's text: HTML and messages as pure functions of a game snapshot.

Nothing here talks to viser: :class:`~server.viewer.view.ClientView` puts
these strings in its panel, and tests read them directly. The status element
``#clp-status`` carries its facts as ``data-*`` attributes (``phase``,
``robot-phase``, ``decision``, ``blinks``, ``cycles``, ``last-truth``,
``last-decision``, ``last-correct``), which the browser test reads.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.recordings import parse_label
from server.game.catalogue import CatalogueEntry
from server.game.events import CycleEnded
from server.game.game import CycleResult, GameSnapshot

Array = NDArray[np.float64]

#: Colour of each action (actor's left, right, top, bottom); LO darker, RO lighter.
ACTION_COLOURS: dict[str, tuple[int, int, int]] = {
    "L": (31, 119, 180),
    "R": (214, 39, 40),
    "T": (44, 160, 44),
    "B": (148, 103, 189),
}

#: Separates a recording's key from its label in the recording dropdown.
OPTION_SEPARATOR = " · "

#: Viser puts an HTML element edge to edge in the panel (its inputs and markdown have
#: this margin): without it the bars' values were cut off at the panel's right edge.
_INSET = "margin:0 0.625rem"


def hypothesis_colour(label: str) -> tuple[int, int, int]:
    """Colour of a hypothesis ``A(OBJ)``: the action's hue, lighter for RO."""
    action, obj = parse_label(label)
    base = np.array(ACTION_COLOURS.get(action, (120, 120, 120)), dtype=float)
    if obj == "RO":
        base = base + 0.4 * (255 - base)
    return tuple(int(c) for c in base)  # type: ignore[return-value]


def hex_colour(colour: tuple[int, int, int]) -> str:
    """``#rrggbb``."""
    return "#{:02x}{:02x}{:02x}".format(*colour)


def recording_option(entry: CatalogueEntry) -> str:
    """The recording dropdown's text for an entry: its key, then its label if it has one."""
    return entry.key if entry.label is None else f"{entry.key}{OPTION_SEPARATOR}{entry.label}"


def option_key(option: str) -> str:
    """The catalogue key of a dropdown text made by :func:`recording_option`."""
    return option.partition(OPTION_SEPARATOR)[0]


@dataclass(frozen=True)
class ViewFacts:
    """What the status shows besides the snapshot: facts of the browser's view."""

    session: str
    """The session's id (the page reads it to use the REST API)."""
    actor: str
    """The actor's kind: ``idle``, ``replay`` or ``drag``."""
    blinks: int
    """Blinks seen by this view."""
    message: str
    """The latest message to the player."""


def status_html(facts: ViewFacts, snap: GameSnapshot | None) -> str:
    """``#clp-status``: phase, decision, the last cycle and the message."""
    attrs: dict[str, Any] = {
        "session": facts.session,
        "phase": "waiting" if snap is None else snap.phase,
        "robot-phase": "rest" if snap is None else snap.robot_phase,
        "blinks": facts.blinks,
        "cycles": 0 if snap is None else snap.cycles,
        "actor": facts.actor,
        "decision": "",
        "last-truth": "",
        "last-decision": "",
        "last-correct": "",
        "blinking": "false" if snap is None else str(snap.blinking).lower(),
    }
    lines = []
    if snap is not None:
        lines.append(
            f"<b>Phase</b>: {snap.phase} · <b>iCub</b>: {snap.robot_phase}"
            + (" · <b>blink!</b>" if snap.blinking else "")
        )
        if snap.decision is not None:
            d = snap.decision
            attrs["decision"] = d.label
            when = (
                ""
                if snap.decision_fraction is None
                else f" at {100 * snap.decision_fraction:.0f} % of the movement"
            )
            lines.append(f"<b>Decision</b>: {html.escape(d.label)}{when}")
        last = snap.last_cycle
        if last is not None:
            attrs["last-truth"] = last.truth or ""
            attrs["last-decision"] = last.decision or ""
            attrs["last-correct"] = "true" if last.correct else "false"
            counter = (
                f"; iCub answered with {last.counter_action} ({last.arm} arm)"
                if last.counter_action
                else ""
            )
            lines.append(
                f"<b>Last</b>: {html.escape(last.name)} — truth {last.truth}, "
                f"decision {last.decision or 'none'}{counter}"
            )
    lines.append(html.escape(facts.message))
    data = " ".join(f'data-{k}="{html.escape(str(v))}"' for k, v in attrs.items())
    body = "<br>".join(lines)
    style = f"font-size:0.85em;line-height:1.4;{_INSET}"
    return f'<div id="clp-status" {data} style="{style}">{body}</div>'


def signals_html(labels: tuple[str, ...], snap: GameSnapshot | None) -> str:
    """``#clp-signals``: one labelled bar per hypothesis, the decided one in bold."""
    signals = np.full(len(labels), 1 / len(labels)) if snap is None else snap.signals
    decided = None if snap is None or snap.decision is None else snap.decision.label
    rows = []
    for label, s in zip(labels, signals, strict=True):
        colour = hex_colour(hypothesis_colour(label))
        weight = "bold" if label == decided else "normal"
        rows.append(
            f'<div data-label="{label}" data-signal="{s:.4f}" style="display:flex;'
            f'align-items:center;gap:6px;font-size:0.8em;font-weight:{weight}">'
            f'<span style="width:44px">{label}</span>'
            f'<div style="flex:1;background:#e6e6e6;height:9px;border-radius:3px">'
            f'<div style="width:{100 * s:.1f}%;background:{colour};height:100%;'
            f'border-radius:3px"></div></div>'
            f'<span style="width:36px;text-align:right">{s:.2f}</span></div>'
        )
    return f'<div id="clp-signals" style="{_INSET}">' + "".join(rows) + "</div>"


def score_html(snap: GameSnapshot | None) -> str:
    """``#clp-score``: right, wrong, late, undecided and the mean decision time."""
    if snap is None:
        right = wrong = late = undecided = 0
        mean = None
    else:
        score = snap.score
        right, wrong, late, undecided = score.right, score.wrong, score.late, score.undecided
        mean = score.mean_decision_percent
    when = "—" if mean is None else f"{mean:.0f} %"
    return (
        f'<div id="clp-score" data-right="{right}" data-wrong="{wrong}" '
        f'data-late="{late}" data-undecided="{undecided}" style="font-size:0.85em;{_INSET}">'
        f"<b>Score</b>: {right} right · {wrong} wrong · {late} late · {undecided} undecided · "
        f"decided at {when} of the movement on average</div>"
    )


def verdict(cycle: CycleResult) -> str:
    """``right``, ``wrong``, ``late`` (decided after the reach had ended) or ``undecided``."""
    if cycle.decision is None:
        return "undecided"
    if cycle.late:
        return "late"
    return "right" if cycle.correct else "wrong"


_VERDICT_COLOURS = {"right": "#2a8a3a", "wrong": "#c0392b", "late": "#c07a00", "undecided": "#666"}


def _percent(fraction: float | None) -> str:
    return "—" if fraction is None else f"{100 * fraction:.0f} %"


def summary_html(cycle: CycleResult | None) -> str:
    """``#clp-summary``: the last round — truth, decision, its time as % of the movement
    and the verdict (right, wrong, late or undecided); empty before the first round."""
    if cycle is None:
        return '<div id="clp-summary" data-verdict=""></div>'
    v = verdict(cycle)
    attrs = {
        "index": cycle.index,
        "truth": cycle.truth or "",
        "decision": cycle.decision or "",
        "percent": "" if cycle.fraction is None else f"{100 * cycle.fraction:.0f}",
        "verdict": v,
    }
    data = " ".join(f'data-{k}="{html.escape(str(x))}"' for k, x in attrs.items())
    answer = (
        f"; iCub answered with {html.escape(cycle.counter_action)} ({cycle.arm} arm)"
        if cycle.counter_action
        else ""
    )
    return (
        f'<div id="clp-summary" {data} role="status" style="font-size:0.85em;'
        f'border-left:4px solid {_VERDICT_COLOURS[v]};padding:2px 6px;margin:4px 0.625rem">'
        f"<b>Round {cycle.index}</b> ({html.escape(cycle.name)}): "
        f'<span style="color:{_VERDICT_COLOURS[v]};font-weight:bold">{v}</span><br>'
        f"truth <b>{html.escape(cycle.truth or 'unknown')}</b> · decision "
        f"<b>{html.escape(cycle.decision or 'none')}</b> at {_percent(cycle.fraction)} "
        f"of the movement{answer}</div>"
    )


def history_html(history: tuple[CycleResult, ...]) -> str:
    """``#clp-history``: the session's last rounds, newest first, one table row each."""
    rows = []
    for c in reversed(history):
        v = verdict(c)
        rows.append(
            f'<tr data-index="{c.index}" data-verdict="{v}"><td>{c.index}</td>'
            f"<td>{html.escape(c.truth or '—')}</td><td>{html.escape(c.decision or '—')}</td>"
            f"<td>{_percent(c.fraction)}</td>"
            f'<td style="color:{_VERDICT_COLOURS[v]}">{v}</td></tr>'
        )
    body = "".join(rows) or '<tr><td colspan="5">No rounds yet.</td></tr>'
    return (
        f'<div style="{_INSET}">'
        '<table id="clp-history" style="font-size:0.8em;width:100%;border-collapse:collapse">'
        '<caption style="text-align:left"><b>Rounds</b></caption>'
        "<thead><tr><th>#</th><th>truth</th><th>decision</th><th>at</th><th>verdict</th>"
        f"</tr></thead><tbody>{body}</tbody></table></div>"
    )


def signal_plot_data(
    snap: GameSnapshot | None, n_labels: int, max_points: int = 200
) -> tuple[Array, ...]:
    """The signal plot's columns: time since the onset (s), the signals of every
    hypothesis (eq. 12), and Υ's decision as a vertical line: a last column that is
    NaN except 0 and 1 at two added samples, both at the decision's time.

    Returns:
        ``2 + n_labels`` float arrays of one length (at least 2), time increasing.
    """
    if snap is None or len(snap.signal_t) < 2:
        return (np.array([0.0, 1.0]), *np.full((n_labels, 2), np.nan), np.full(2, np.nan))
    n = len(snap.signal_t)
    keep = np.arange(0, n, max(1, int(np.ceil(n / max_points))))
    if keep[-1] != n - 1:
        keep = np.append(keep, n - 1)
    t, rows = snap.signal_t[keep], snap.signal_history[keep]
    mark = np.full(len(t), np.nan)
    td = snap.decision_since_onset
    if snap.decision is not None and td is not None:
        k = int(np.searchsorted(t, td))
        at = snap.signal_history[min(int(np.searchsorted(snap.signal_t, td)), n - 1)]
        t = np.insert(t, k, [td, td])
        rows = np.insert(rows, k, [at, at], axis=0)
        mark = np.insert(mark, k, [0.0, 1.0])
    return (t, *rows.T, mark)


def cycle_message(cycle: CycleEnded) -> str:
    """The message to the player when a cycle ends."""
    verdict = "right" if cycle.correct else "wrong"
    if cycle.decision is None:
        verdict = "undecided"
    elif cycle.late:
        verdict = "late: decided after the reach had ended"
    return (
        f"Cycle {cycle.index}: you did {cycle.truth}, iCub recognized "
        f"{cycle.decision or 'nothing'} — {verdict}."
    )


def ended_markdown(reason: str) -> str:
    """The panel's last words when the game has ended."""
    return f"**This game has ended** ({html.escape(reason)}). Reload the page to play again."
