"""The run figures (docs/outputs.md): ``weights.png`` (the paper's Fig. 6) and ``trajectory.png``.

Both take the timeline rows of ``timeline.csv`` (one dict a tick, values as
numbers or as the strings ``csv.DictReader`` gives) and write a PNG of a fixed
pixel size, so reports and tests can rely on the dimensions. Matplotlib runs
on the Agg canvas directly (no pyplot, no global figure state), so figures can
be drawn from any thread.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

WEIGHT_COLUMNS = ("w_mobile", "w_acquisition", "w_retract")
POSE_COLUMNS = ("true_x", "true_y", "true_theta", "est_x", "est_y", "est_theta")

# Pixel size of each figure: (width, height) at FIGURE_DPI.
WEIGHTS_SIZE_PX = (1000, 450)
TRAJECTORY_SIZE_PX = (900, 700)
FIGURE_DPI = 100

_WEIGHT_STYLE = {
    "w_mobile": ("Mobile", "tab:blue"),
    "w_acquisition": ("Manipulator Acquisition", "tab:green"),
    "w_retract": ("Manipulator Retract", "tab:red"),
}


class FigureError(ValueError):
    """Timeline rows (or a scenario) that cannot be drawn; says which row and column."""


class PhaseSpan(NamedTuple):
    """A run of consecutive ticks in one phase: [start, end] in s of simulated time."""

    start: float
    end: float
    phase: str


def column(rows: Sequence[dict], name: str, *, allow_missing: bool = False) -> np.ndarray:
    """Column ``name`` of ``rows`` as a float array (n,).

    ``allow_missing``: an absent or empty cell becomes NaN (a gap in a plotted
    line, e.g. before localization has a pose) instead of an error.

    Raises:
        FigureError: a row lacks the column, or a cell is not a number.
    """
    out = np.empty(len(rows))
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise FigureError(f"row {i}: expected a dict of timeline columns, got {type(row).__name__}")
        cell = row.get(name)
        if cell is None or (isinstance(cell, str) and cell.strip() == ""):
            if allow_missing:
                out[i] = math.nan
                continue
            raise FigureError(f"row {i}: missing column {name!r}")
        try:
            out[i] = float(cell)
        except (TypeError, ValueError):
            raise FigureError(f"row {i}: column {name!r} is not a number: {cell!r}") from None
    return out


def time_column(rows: Sequence[dict]) -> np.ndarray:
    """The ``t`` column (n,), checked finite and non-decreasing.

    Raises:
        FigureError: no rows, a non-finite time, or time going backwards.
    """
    if len(rows) == 0:
        raise FigureError("no timeline rows to plot")
    t = column(rows, "t")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise FigureError(f"row {bad[0]}: column 't' is not finite: {t[bad[0]]}")
    back = np.flatnonzero(np.diff(t) < 0.0)
    if back.size:
        i = back[0] + 1
        raise FigureError(f"row {i}: time goes backwards ({t[i - 1]} -> {t[i]})")
    return t


def phase_spans(t: np.ndarray, phases: Sequence[str]) -> list[PhaseSpan]:
    """Group consecutive equal phases into spans; a span ends where the next begins.

    t: (n,) s, non-decreasing; phases: n labels. Returns spans in time order.
    """
    spans: list[PhaseSpan] = []
    if len(t) == 0:
        return spans
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phases[i] != phases[start]:
            end = float(t[i]) if i < len(t) else float(t[-1])
            spans.append(PhaseSpan(float(t[start]), end, str(phases[start])))
            start = i
    return spans


def _phase_labels(rows: Sequence[dict]) -> list[str]:
    labels = []
    for i, row in enumerate(rows):
        phase = row.get("phase")
        if phase is None:
            raise FigureError(f"row {i}: missing column 'phase'")
        labels.append(str(phase))
    return labels


def _new_figure(size_px: tuple[int, int]) -> Figure:
    fig = Figure(figsize=(size_px[0] / FIGURE_DPI, size_px[1] / FIGURE_DPI), dpi=FIGURE_DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # No bbox_inches="tight": it would change the pixel size from run to run.
    fig.savefig(path, format="png", dpi=FIGURE_DPI)
    return path


def plot_weights(rows: Sequence[dict], path: str | Path) -> Path:
    """Draw the paper's Fig. 6: w_mobile, w_acquisition, w_retract (Eq. 1-7) over t, phases shaded.

    rows: timeline rows with at least ``t``, the three weights and ``phase``.
    Writes a PNG of ``WEIGHTS_SIZE_PX`` to ``path`` and returns the path.

    Raises:
        FigureError: empty rows, a missing or non-numeric cell, time going backwards.
    """
    t = time_column(rows)
    weights = {name: column(rows, name) for name in WEIGHT_COLUMNS}
    spans = phase_spans(t, _phase_labels(rows))

    fig = _new_figure(WEIGHTS_SIZE_PX)
    ax = fig.add_subplot(1, 1, 1)
    shades = _phase_colours([s.phase for s in spans])
    for span in spans:
        ax.axvspan(span.start, span.end, color=shades[span.phase], alpha=0.35, linewidth=0)
    for name in WEIGHT_COLUMNS:
        label, colour = _WEIGHT_STYLE[name]
        # Mobile drawn widest and first: where weights coincide at 1 it still shows.
        ax.plot(t, weights[name], color=colour, linewidth=3.2 if name == "w_mobile" else 1.6, label=label)
    # Phase names at the top of their band, only where there is room for text.
    t_range = max(float(t[-1] - t[0]), 1e-9)
    for span in spans:
        if (span.end - span.start) / t_range > 0.06:
            ax.text((span.start + span.end) / 2, 1.08, span.phase, ha="center", va="bottom", fontsize=8)
    ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    ax.set_ylim(-0.05, 1.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("weight")
    fig.suptitle("Weights of the behaviours (paper Fig. 6)")
    ax.grid(True, alpha=0.3)
    # Legend above the axes so it never hides a weight or a phase name.
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=8, ncol=3, frameon=False)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.86, bottom=0.12)
    return _save(fig, path)


def _phase_colours(phases: Iterable[str]) -> dict[str, Any]:
    palette = ["#dddddd", "#cfe2f3", "#d9ead3", "#fff2cc", "#f4cccc", "#d9d2e9", "#fce5cd"]
    colours: dict[str, Any] = {}
    for phase in phases:
        if phase not in colours:
            colours[phase] = palette[len(colours) % len(palette)]
    return colours


def _points(points: Sequence, what: str) -> np.ndarray:
    """Pick/place points as an (n, 2) array; a third coordinate (height) is ignored."""
    if len(points) == 0:
        return np.zeros((0, 2))
    try:
        arr = np.array([np.asarray(p, dtype=float).reshape(-1)[:2] for p in points])
    except (TypeError, ValueError):
        raise FigureError(f"{what}: expected a list of (x, y) points, got {points!r}") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
        raise FigureError(f"{what}: expected finite (x, y) points, got {points!r}")
    return arr


def box_corners(center, size, yaw: float) -> np.ndarray:
    """Corners (4, 2) of a box obstacle of ``size`` [sx, sy] m centred at ``center``, rotated by ``yaw`` rad."""
    hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center, dtype=float)[:2]


def _draw_map(ax, scenario) -> None:
    for wall in getattr(scenario, "walls", []):
        a, b = np.asarray(wall.start, dtype=float), np.asarray(wall.end, dtype=float)
        ax.plot([a[0], b[0]], [a[1], b[1]], color="black", linewidth=2.5, solid_capstyle="round")
    for obstacle in getattr(scenario, "obstacles", []):
        patch: Circle | Polygon
        if obstacle.shape == "circle":
            patch = Circle(tuple(np.asarray(obstacle.center, dtype=float)[:2]), float(obstacle.radius))
        elif obstacle.shape == "box":
            patch = Polygon(box_corners(obstacle.center, obstacle.size, float(obstacle.yaw)), closed=True)
        else:
            raise FigureError(f"obstacle shape {obstacle.shape!r}: expected 'circle' or 'box'")
        patch.set_facecolor("#b7b7b7")
        patch.set_edgecolor("#555555")
        ax.add_patch(patch)
    for mover in getattr(scenario, "movers", []):
        wp = np.asarray(mover.waypoints, dtype=float)
        if getattr(mover, "loop", False) and len(wp) > 2:
            wp = np.vstack([wp, wp[:1]])
        ax.plot(wp[:, 0], wp[:, 1], color="tab:purple", linestyle=":", linewidth=1.2)


def plot_trajectory(scenario, rows: Sequence[dict], picks: Sequence, places: Sequence, path: str | Path,
                    routes: Sequence = ()) -> Path:
    """Draw the map (walls, obstacles, movers' routes), the true and estimated paths, picks and places,
    and the route layer's planned routes (``routes``: (K, 2) waypoint arrays, from ``plan/route``).

    scenario: a ``shared.scenario.Scenario`` (walls, obstacles, movers are read).
    rows: timeline rows with ``true_x``, ``true_y``; ``est_x``, ``est_y`` may be empty
    (no estimate yet). picks, places: (x, y) or (x, y, z) points in m.
    Writes a PNG of ``TRAJECTORY_SIZE_PX`` to ``path`` and returns the path.

    Raises:
        FigureError: empty rows, a missing or non-numeric cell, bad points.
    """
    time_column(rows)
    true_xy = np.column_stack([column(rows, "true_x"), column(rows, "true_y")])
    est_xy = np.column_stack(
        [column(rows, "est_x", allow_missing=True), column(rows, "est_y", allow_missing=True)]
    )
    pick_xy = _points(picks, "picks")
    place_xy = _points(places, "places")

    fig = _new_figure(TRAJECTORY_SIZE_PX)
    ax = fig.add_subplot(1, 1, 1)
    _draw_map(ax, scenario)
    ax.plot(true_xy[:, 0], true_xy[:, 1], color="tab:blue", linewidth=1.8, label="true path")
    ax.plot(est_xy[:, 0], est_xy[:, 1], color="tab:orange", linewidth=1.2, linestyle="--", label="estimated path")
    for i, wp in enumerate(routes):
        wp = _points(wp, "routes")
        ax.plot(wp[:, 0], wp[:, 1], color="tab:green", linewidth=1.0, linestyle=":", marker=".", markersize=4,
                alpha=0.8, label="planned routes" if i == 0 else None)
    ax.plot(true_xy[0, 0], true_xy[0, 1], marker="o", color="tab:blue", markersize=7, linestyle="none", label="start")
    if len(pick_xy):
        ax.plot(pick_xy[:, 0], pick_xy[:, 1], marker="^", color="tab:green", markersize=10, linestyle="none", label="pick")
    if len(place_xy):
        ax.plot(place_xy[:, 0], place_xy[:, 1], marker="s", color="tab:red", markersize=9, linestyle="none", label="place")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Trajectory: {getattr(scenario, 'name', '')}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.93, bottom=0.08)
    return _save(fig, path)
