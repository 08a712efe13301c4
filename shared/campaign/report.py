"""The campaign's summary: success rates with Wilson intervals, failure causes, plots, campaign.json.

A failure's cause is read from the run's own outputs (metrics.json, case.json), never inferred
from the scenario: a collision (what touched what), a run that ended abnormally (a service died,
the wall-clock limit), the coordinator's per-task ``failure`` when metrics.json has it, the
localization error beyond LOCALIZATION_LOST_M, and otherwise what the tasks reached by max_time.
"""

from __future__ import annotations

import html
import json
import math
import re
from collections import Counter
from pathlib import Path
from statistics import median

from shared.campaign.runner import CampaignError, list_cases

Z_95 = 1.959964  # standard normal quantile of 97.5 %
# A run whose position estimate was ever this far from the truth had lost its localization.
LOCALIZATION_LOST_M = 0.5
THUMBNAILS_MAX = 24  # failed trajectories in the grid
ABNORMAL_ENDS = ("wall_timeout", "interrupted", "startup_timeout", "startup_failed")


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % for the default z); (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def failure_cause(metrics: dict, case: dict) -> str | None:
    """Why a run failed, from what the run recorded; None for a success."""
    if not metrics:
        return f"no metrics.json (exit code {case.get('exit_code')})"
    if metrics.get("success"):
        return None
    events = metrics.get("collision_events") or []
    if metrics.get("collisions", 0) > 0:
        first = events[0] if events else {}
        thing = re.sub(r"[\[:].*", "", str(first.get("with", "?")))  # "obstacle[3]" -> "obstacle": the kind
        return f"collision: {first.get('part', '?')} with {thing}"
    ended = str(metrics.get("ended_by", "?"))
    if ended.startswith("service_died") or ended in ABNORMAL_ENDS:
        return f"ended: {ended}"
    tasks = metrics.get("tasks") or []
    for t in tasks:
        if not t.get("placed") and t.get("failure"):  # the coordinator's own reason (metrics.json, when present)
            return f"task failure: {t['failure']}"
    lost = (metrics.get("localization") or {}).get("max_position_error_m")
    if lost is not None and lost > LOCALIZATION_LOST_M:
        return "localization lost"
    unfinished = [t for t in tasks if not t.get("placed")]
    if not unfinished:
        return f"ended: {ended}"
    t = unfinished[0]
    if ended == "max_time":
        return "max_time: " + ("picked, not placed" if t.get("picked") else "not picked")
    if t.get("picked") and t.get("t_placed_s") is not None:
        return "placed off target"
    return f"{ended}: a task " + ("picked, not placed" if t.get("picked") else "not picked")


def collect(folder: Path) -> list[dict]:
    """One record per scenario of the campaign; ``finished`` false for the ones not run yet."""
    manifest_path = folder / "manifest.json"
    manifest = json.loads(manifest_path.read_text()).get("scenarios", {}) if manifest_path.exists() else {}
    records = []
    for scenario in list_cases(folder):
        name = scenario.stem
        run = folder / "runs" / name
        case = _read_json(run / "case.json")
        metrics = _read_json(run / "metrics.json") if case else {}
        tasks = metrics.get("tasks") or []
        records.append({
            "name": name,
            "profile": manifest.get(name, {}).get("profile") or name.split("-s")[0],
            "finished": bool(case),
            "success": bool(metrics.get("success")),
            "cause": failure_cause(metrics, case) if case else None,
            "ended_by": metrics.get("ended_by"),
            "tasks": len(tasks),
            "tasks_placed": sum(bool(t.get("placed")) for t in tasks),
            "place_errors_m": [t.get("place_error_m") for t in tasks if t.get("placed")],
            "collisions": metrics.get("collisions"),
            "sim_time_s": metrics.get("sim_time_s"),
            "wall_time_s": metrics.get("wall_time_s"),
            "command": case.get("command"),
            "trajectory": f"runs/{name}/trajectory.png" if (run / "trajectory.png").exists() else None,
        })
    return records


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _rate(successes: int, n: int) -> dict:
    lo, hi = wilson_interval(successes, n)
    return {"cases": n, "successes": successes, "success_rate": round(successes / n, 4) if n else None,
            "success_interval_95": [round(lo, 4), round(hi, 4)]}


def summarise(records: list[dict]) -> dict:
    """campaign.json: every case, the totals, per profile and per failure cause."""
    done = [r for r in records if r["finished"]]
    n = len(done)
    ok = sum(r["success"] for r in done)
    errors = [e for r in done for e in r["place_errors_m"] if e is not None]
    walls = [r["wall_time_s"] for r in done if r["wall_time_s"] is not None]
    sims = [r["sim_time_s"] for r in done if r["sim_time_s"] is not None]
    summary = _rate(ok, n) | {
        "not_run": len(records) - n,
        "tasks": sum(r["tasks"] for r in done),
        "tasks_placed": sum(r["tasks_placed"] for r in done),
        "collisions": sum(r["collisions"] or 0 for r in done),
        "runs_with_collisions": sum(bool(r["collisions"]) for r in done),
        "place_error_median_m": round(median(errors), 4) if errors else None,
        "place_error_max_m": round(max(errors), 4) if errors else None,
        "sim_time_median_s": round(median(sims), 3) if sims else None,
        "wall_time_median_s": round(median(walls), 3) if walls else None,
        "wall_time_total_s": round(sum(walls), 3),
    }
    profiles = {}
    for name in sorted({r["profile"] for r in done}):
        mine = [r for r in done if r["profile"] == name]
        profiles[name] = _rate(sum(r["success"] for r in mine), len(mine))
    causes = {}
    for cause, count in sorted(Counter(r["cause"] for r in done if r["cause"]).items(), key=lambda kv: (-kv[1], kv[0])):
        lo, hi = wilson_interval(count, n)
        causes[cause] = {"count": count, "fraction": round(count / n, 4), "interval_95": [round(lo, 4), round(hi, 4)]}
    return {"summary": summary, "profiles": profiles, "causes": causes, "cases": records}


def write_report(folder: Path) -> dict:
    """Write campaign.json, report.md, report.html and the figures into folder; return campaign.json's data.

    Raises:
        CampaignError: no scenarios in folder, or none has finished.
    """
    records = collect(folder)
    if not any(r["finished"] for r in records):
        raise CampaignError(f"no finished case in {folder}/runs yet (run `mobman campaign run {folder}`)")
    data = summarise(records)
    figures = _figures(folder, data)
    (folder / "campaign.json").write_text(json.dumps(data, indent=1) + "\n")
    (folder / "report.md").write_text(_markdown(data, figures))
    (folder / "report.html").write_text(_html(data, figures))
    return data


# -- figures -------------------------------------------------------------------------------------

def _figures(folder: Path, data: dict) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    done = [r for r in data["cases"] if r["finished"]]
    out = {}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    errors = [100 * e for r in done for e in r["place_errors_m"] if e is not None]
    axes[0].hist(errors, bins=15, color="tab:green")
    axes[0].set_xlabel("place error of placed objects [cm]")
    axes[0].set_ylabel("tasks")
    for ax, key, label in ((axes[1], "sim_time_s", "simulated time [s]"), (axes[2], "wall_time_s", "wall time per run [s]")):
        for success, color, name in ((True, "tab:blue", "succeeded"), (False, "tab:red", "failed")):
            values = [r[key] for r in done if r["success"] == success and r[key] is not None]
            if values:
                ax.hist(values, bins=15, color=color, alpha=0.6, label=name)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "distributions.png", dpi=80)
    plt.close(fig)
    out["distributions"] = "distributions.png"

    failed = [r for r in done if not r["success"] and r["trajectory"]][:THUMBNAILS_MAX]
    if failed:
        cols = min(4, len(failed))
        rows = math.ceil(len(failed) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
        for ax in axes.ravel():
            ax.axis("off")
        for ax, r in zip(axes.ravel(), failed):
            ax.imshow(mpimg.imread(folder / r["trajectory"]))
            ax.set_title(f"{r['name']}\n{r['cause']}", fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / "failed_trajectories.png", dpi=80)
        plt.close(fig)
        out["failed"] = "failed_trajectories.png"
    return out


# -- text ----------------------------------------------------------------------------------------

def _pct(rate: dict) -> str:
    if rate["success_rate"] is None:
        return "–"
    lo, hi = rate["success_interval_95"]
    return f"{100 * rate['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _tables(data: dict) -> list[tuple[str, list[str], list[list[str]]]]:
    """The report's tables as (title, header, rows), shared by the Markdown and the HTML."""
    s = data["summary"]
    overall = [["cases run", str(s["cases"]) + (f" ({s['not_run']} not run yet)" if s["not_run"] else "")],
               ["succeeded", f"{s['successes']}: {_pct(s)}"],
               ["tasks placed", f"{s['tasks_placed']} of {s['tasks']}"],
               ["collisions", f"{s['collisions']} in {s['runs_with_collisions']} runs"],
               ["place error median / max", _cm(s["place_error_median_m"]) + " / " + _cm(s["place_error_max_m"])],
               ["simulated time median", _s(s["sim_time_median_s"])],
               ["wall time per run, median", _s(s["wall_time_median_s"])],
               ["wall time, sum over runs", _s(s["wall_time_total_s"])]]
    profiles = [[f"`{name}`", str(r["cases"]), str(r["successes"]), _pct(r)] for name, r in data["profiles"].items()]
    causes = [[c, str(v["count"]), f"{100 * v['fraction']:.1f} % [{100 * v['interval_95'][0]:.1f}, {100 * v['interval_95'][1]:.1f}]"]
              for c, v in data["causes"].items()]
    cases = [[r["name"], r["profile"], "yes" if r["success"] else ("not run" if not r["finished"] else "no"),
              r["cause"] or "", f"{r['tasks_placed']}/{r['tasks']}", str(r["collisions"] if r["collisions"] is not None else ""),
              _s(r["sim_time_s"]), _s(r["wall_time_s"]), f"`{r['command']}`" if r["command"] and not r["success"] else ""]
             for r in data["cases"]]
    return [
        ("Overall (success rate with its 95 % Wilson interval)", ["", ""], overall),
        ("Per profile", ["profile", "cases", "succeeded", "rate [95 % interval]"], profiles),
        ("Failure causes (share of all runs)", ["cause", "runs", "share [95 % interval]"], causes),
        ("Every run", ["scenario", "profile", "success", "failure cause", "tasks placed", "collisions", "sim time",
                       "wall time", "reproduce (failed runs)"], cases),
    ]


def _cm(m) -> str:
    return "–" if m is None else f"{100 * m:.1f} cm"


def _s(x) -> str:
    return "–" if x is None else f"{x:.1f} s"


def _markdown(data: dict, figures: dict[str, str]) -> str:
    lines = ["# Campaign report", ""]
    for title, header, rows in _tables(data):
        lines += [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
        lines.append("")
    lines += ["## Distributions", "", f"![distributions]({figures['distributions']})", ""]
    if "failed" in figures:
        lines += ["## Failed trajectories", "", f"![failed trajectories]({figures['failed']})", ""]
    return "\n".join(lines)


def _html(data: dict, figures: dict[str, str]) -> str:
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>Campaign report</title>",
             "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin-bottom:1.5em}"
             "td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px;text-align:left}code{font-size:11px}</style>",
             "</head><body><h1>Campaign report</h1>"]
    for title, header, rows in _tables(data):
        parts.append(f"<h2>{html.escape(title)}</h2><table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>")
        for row in rows:
            cells = []
            for cell in row:
                text = html.escape(cell.strip("`")) if cell.startswith("`") else html.escape(cell)
                cells.append(f"<td><code>{text}</code></td>" if cell.startswith("`") else f"<td>{text}</td>")
            parts.append("<tr>" + "".join(cells) + "</tr>")
        parts.append("</table>")
    parts.append(f"<h2>Distributions</h2><img src='{figures['distributions']}' alt='distributions'>")
    if "failed" in figures:
        parts.append(f"<h2>Failed trajectories</h2><img src='{figures['failed']}' alt='failed trajectories'>")
    parts.append("</body></html>\n")
    return "\n".join(parts)
