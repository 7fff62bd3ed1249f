"""Scenario events on the run figures: where they fired, and the cables they broke."""

from __future__ import annotations

from cdpr_cosim.cosim.recorder import Results


def mark_events(axes, results: Results) -> None:
    """A dotted grey line at each fired scenario event (results.info.events) on every axes, its number on top."""
    for e in results.info.events:
        for k, ax in enumerate(axes):
            ax.axvline(e["time"], color="0.45", lw=1.0, ls=":", zorder=4)
            if k == 0:
                ax.text(e["time"], 1.0, f" {e['index']}", transform=ax.get_xaxis_transform(), ha="left", va="top",
                        color="0.3", fontsize="x-small")


def broken_from(results: Results, scenario) -> dict[int, float]:
    """The cables (1-based) a scenario event broke, with the time from which they apply nothing."""
    out: dict[int, float] = {}
    events = getattr(scenario, "events", None) or []
    for e in results.info.events:
        if e["index"] <= len(events) and events[e["index"] - 1].break_cable is not None:
            out.setdefault(events[e["index"] - 1].break_cable, e["time"])
    return out
