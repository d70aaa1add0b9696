"""`DIR/report/` of a campaign: success rates, distributions, the worst flights and how to re-fly them.

Files:
- `report.md`: the campaign, the success rate per controller and mission (and how many flights
  entered an obstacle: no-fly violations, which a completed flight can have), medians and spreads of
  the metrics, the tube containment of the tube MPCs, and the five worst flights per controller,
  each with the one `tiltrotor fly ... --set NAME=VALUE` command that re-flies it alone.
- `success.png`: success rate (outcome completed) per controller and mission.
- `mse.png`: box plots per controller of the position MSE (x + y + z, completed flights) [m^2].
- `clearance.png`: of the least obstacle clearance of B and the load [m] (missions with obstacles).
- `containment.png`: of the tube containment (tube MPCs).
- `step_time_p99.png`: of the p99 step time of each controller [ms].
A figure whose metric no flight has is not drawn.

Worst flights: first those that did not complete (the earliest end first), then the most no-fly
violations, then the largest position MSE.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bridge.campaign.results import number, ok

WORST_PER_CONTROLLER = 5
FIGURE_SIZE = (7.0, 4.0)  # [in]


def position_mse(row: dict) -> float:
    """mse.x + mse.y + mse.z of a row [m^2] (NaN when missing)."""
    return sum(number(row, f"mse.{axis}") for axis in ("x", "y", "z"))


def step_time_p99(row: dict) -> float:
    """The p99 of the controller's own step time [ms] (the summary keys it by the controller's name)."""
    return number(row, f"step_time_ms.{row.get('controller')}.p99")


def perturbation_values(row: dict) -> dict[str, float]:
    """The row's perturbation values by flight-level name."""
    prefix = "perturbation."
    return {k[len(prefix) :]: v for k, v in row.items() if k.startswith(prefix) and v is not None}


def fly_command(row: dict, label: str) -> str:
    """The one command that re-flies this row alone (`label`: the mission as the campaign named it)."""
    parts = ["tiltrotor", "fly", label, "--controller", str(row["controller"]), "--seed", str(int(row["seed"]))]
    for name, value in sorted(perturbation_values(row).items()):
        parts += ["--set", f"{name}={float(value)!r}"]
    return " ".join(shlex.quote(p) for p in parts)


def badness(row: dict) -> tuple:
    """Sort key: worst first (see module docstring)."""
    completed = ok(row)
    duration = number(row, "duration_s")
    violations = number(row, "no_fly_violations")
    mse = position_mse(row)
    return (
        completed,
        duration if not completed and not math.isnan(duration) else math.inf,
        -(violations if not math.isnan(violations) else 0.0),
        -(mse if not math.isnan(mse) else math.inf),
    )


def worst_flights(rows: Sequence[dict], controller: str, n: int = WORST_PER_CONTROLLER) -> list[dict]:
    """The n worst flights of a controller."""
    return sorted((r for r in rows if r.get("controller") == controller), key=badness)[:n]


def _canvas(size=FIGURE_SIZE):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, dpi=110)
    FigureCanvasAgg(figure)
    return figure


def _boxes(
    path: Path, controllers: Sequence[str], values: dict[str, list[float]], ylabel: str, title: str, log: bool
) -> bool:
    data = {c: [v for v in values.get(c, []) if math.isfinite(v)] for c in controllers}
    shown = [c for c in controllers if data[c]]
    if not shown:
        return False
    figure = _canvas()
    ax = figure.add_subplot(1, 1, 1)
    ax.boxplot([data[c] for c in shown], showfliers=True)
    ax.set_xticks(range(1, len(shown) + 1), [f"{c}\n(n = {len(data[c])})" for c in shown])
    if log and all(v > 0 for c in shown for v in data[c]):
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path)
    return True


def _success_figure(path: Path, controllers, missions, rate) -> None:
    figure = _canvas()
    ax = figure.add_subplot(1, 1, 1)
    width = 0.8 / max(1, len(missions))
    x = np.arange(len(controllers))
    for j, mission in enumerate(missions):
        heights = [
            100.0 * rate.get((c, mission), (0, 0))[0] / max(1, rate.get((c, mission), (0, 0))[1]) for c in controllers
        ]
        bars = ax.bar(x + (j - (len(missions) - 1) / 2) * width, heights, width, label=mission)
        for bar, c in zip(bars, controllers, strict=True):
            done, total = rate.get((c, mission), (0, 0))
            ax.annotate(
                f"{done}/{total}",
                (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize=7,
            )
    ax.set_xticks(x, list(controllers))
    ax.set_ylim(0, 110)
    ax.set_ylabel("flights completed [%]")
    ax.set_title("success rate per controller and mission")
    ax.legend(fontsize=7, loc="lower right")
    figure.tight_layout()
    figure.savefig(path)


def _median(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) if finite else math.nan


def _fmt(value: float, spec: str = ".3g") -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def write_report(rows: Sequence[dict], campaign, directory: Path) -> list[Path]:
    """Write the report of `rows` (the campaign's results so far) into `directory`; the files written."""
    directory.mkdir(parents=True, exist_ok=True)
    labels = {m.name: m.label for m in campaign.missions}
    controllers = [c for c in campaign.controllers if any(r.get("controller") == c for r in rows)]
    missions = [m.name for m in campaign.missions if any(r.get("mission") == m.name for r in rows)]
    rate = {}
    for row in rows:
        key = (row.get("controller"), row.get("mission"))
        done, total = rate.get(key, (0, 0))
        rate[key] = (done + (1 if ok(row) else 0), total + 1)
    written = []
    _success_figure(directory / "success.png", controllers, missions, rate)
    written.append(directory / "success.png")
    by = {c: [r for r in rows if r.get("controller") == c] for c in controllers}
    metrics = {
        "mse.png": (
            {c: [position_mse(r) for r in by[c] if ok(r)] for c in controllers},
            "position MSE x + y + z [m^2]",
            "tracking error (completed flights)",
            True,
        ),
        "clearance.png": (
            {c: [number(r, "min_obstacle_clearance_m") for r in by[c]] for c in controllers},
            "least clearance of B and load [m]",
            "obstacle clearance (every flight)",
            False,
        ),
        "containment.png": (
            {c: [number(r, "tube_containment") for r in by[c]] for c in controllers},
            "outer steps in the tube [-]",
            "tube containment",
            False,
        ),
        "step_time_p99.png": (
            {c: [step_time_p99(r) for r in by[c]] for c in controllers},
            "p99 step time [ms]",
            "controller step time, p99 per flight",
            True,
        ),
    }
    for name, (values, ylabel, title, log) in metrics.items():
        if _boxes(directory / name, controllers, values, ylabel, title, log):
            written.append(directory / name)
    lines = [
        f"# Campaign {campaign.name}",
        "",
        campaign.description,
        "",
        f"{len(rows)} of {campaign.size} flights; missions {', '.join(missions)}; controllers {', '.join(controllers)}; "
        f"seeds {campaign.seeds[0]}..{campaign.seeds[-1]}, {campaign.draws} draw(s) each; campaign seed {campaign.seed}.",
        "",
        "Perturbations: " + (", ".join(f"`{n}` {d}" for n, d in campaign.perturbations) or "none") + ".",
        "",
        "## Success rate (outcome completed)",
        "",
        "| controller | " + " | ".join(missions) + " | outcomes | flights with no-fly violations |",
        "|---|" + "---|" * len(missions) + "---|---|",
    ]
    for c in controllers:
        cells = []
        for m in missions:
            done, total = rate.get((c, m), (0, 0))
            cells.append(f"{100.0 * done / total:.0f} % ({done}/{total})" if total else "–")
        counts: dict[str, int] = {}
        for r in by[c]:
            counts[r.get("outcome")] = counts.get(r.get("outcome"), 0) + 1
        inside = sum(1 for r in by[c] if number(r, "no_fly_violations") > 0)
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        lines.append(f"| {c} | " + " | ".join(cells) + f" | {outcomes} | {inside} of {len(by[c])} |")
    lines += [
        "",
        "## Metrics per controller (median, and 10th-90th percentile)",
        "",
        "| controller | position MSE [m^2] (completed) | least clearance [m] | tube containment | p99 step time [ms] |",
        "|---|---|---|---|---|",
    ]
    for c in controllers:
        cells = []
        for values in (
            [position_mse(r) for r in by[c] if ok(r)],
            [number(r, "min_obstacle_clearance_m") for r in by[c]],
            [number(r, "tube_containment") for r in by[c]],
            [step_time_p99(r) for r in by[c]],
        ):
            finite = [v for v in values if math.isfinite(v)]
            if finite:
                lo, hi = np.percentile(finite, [10, 90])
                cells.append(f"{_fmt(_median(finite))} ({_fmt(lo)}–{_fmt(hi)})")
            else:
                cells.append("–")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "Figures: " + ", ".join(f"[{p.name}]({p.name})" for p in written), ""]
    lines += ["## The worst flights per controller", ""]
    lines.append(
        "Failed flights first (earliest end first), then the most no-fly violations, then the largest position MSE."
    )
    for c in controllers:
        lines += [
            "",
            f"### {c}",
            "",
            "| index | mission | seed | outcome | position MSE [m^2] | least clearance [m] | no-fly steps | re-fly alone |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in worst_flights(rows, c):
            label = labels.get(r.get("mission"), str(r.get("mission_file")))
            lines.append(
                f"| {r['index']} | {r.get('mission')} | {r.get('seed')} | {r.get('outcome')} | "
                f"{_fmt(position_mse(r))} | {_fmt(number(r, 'min_obstacle_clearance_m'))} | "
                f"{_fmt(number(r, 'no_fly_violations'), '.0f')} | `{fly_command(r, label)}` |"
            )
    (directory / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    written.append(directory / "report.md")
    return written
