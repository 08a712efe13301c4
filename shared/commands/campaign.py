"""``mobman campaign generate|run|report``: many random missions and their success table (docs/campaign.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shared.campaign.generate import SENSOR_PROFILES, GenerationError, write_campaign
from shared.campaign.profiles import DEFAULT_PROFILE, PROFILES
from shared.campaign.runner import DEFAULT_PORTS, CampaignError, run_campaign


def generate(args: argparse.Namespace) -> int:
    if args.n < 1:
        print(f"mobman campaign generate: --n must be >= 1, got {args.n}", file=sys.stderr)
        return 2
    if args.max_time is not None and args.max_time <= 0:
        print(f"mobman campaign generate: --max-time must be > 0, got {args.max_time}", file=sys.stderr)
        return 2
    try:
        paths = write_campaign(Path(args.out), PROFILES[args.profile], args.n, args.seed, max_time=args.max_time,
                               sensors=args.sensors, first=args.first)
    except GenerationError as exc:
        print(f"mobman campaign generate: {exc}", file=sys.stderr)
        return 2
    print(f"mobman campaign generate: {len(paths)} {args.profile} scenarios (seed {args.seed}) in {Path(args.out) / 'scenarios'}")
    return 0


def _ports(text: str) -> tuple[int, int]:
    lo, sep, hi = text.partition("-")
    if not sep or not lo.isdigit() or not hi.isdigit():
        raise argparse.ArgumentTypeError(f"expected LO-HI, got {text!r}")
    return int(lo), int(hi)


def run(args: argparse.Namespace) -> int:
    try:
        counts = run_campaign(Path(args.dir), jobs=args.jobs, resume=args.resume, ports=args.ports,
                              max_wall=args.max_wall, dask_address=args.dask, quiet=args.quiet)
    except CampaignError as exc:
        print(f"mobman campaign run: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mobman campaign run: interrupted; `--resume` goes on where it stopped", file=sys.stderr)
        return 130
    print(f"mobman campaign run: {counts['successes']}/{counts['total']} succeeded ({counts['ran']} run now, "
          f"{counts['skipped']} finished before); `mobman campaign report {args.dir}` for the table")
    return 0


def report(args: argparse.Namespace) -> int:
    from shared.campaign.report import write_report

    try:
        summary = write_report(Path(args.dir))
    except CampaignError as exc:
        print(f"mobman campaign report: {exc}", file=sys.stderr)
        return 2
    s = summary["summary"]
    lo, hi = s["success_interval_95"]
    print(f"mobman campaign report: {s['successes']}/{s['cases']} succeeded ({100 * s['success_rate']:.1f} %, "
          f"95 % interval {100 * lo:.1f}–{100 * hi:.1f} %); {Path(args.dir) / 'report.md'}, report.html, campaign.json")
    if args.min_success is not None and s["success_rate"] < args.min_success:
        print(f"mobman campaign report: success rate {s['success_rate']:.3f} below --min-success {args.min_success}",
              file=sys.stderr)
        return 1
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("campaign", help="random scenarios in bulk: generate, run (here or on Dask), report")
    sub = p.add_subparsers(dest="campaign_command", metavar="STEP", required=True)

    g = sub.add_parser("generate", help="draw N feasible scenarios from a profile into DIR/scenarios")
    g.add_argument("--n", type=int, required=True, help="how many scenarios")
    g.add_argument("--seed", type=int, required=True, help="campaign seed: the same seed writes the same files")
    g.add_argument("--out", required=True, help="campaign folder")
    g.add_argument("--profile", choices=sorted(PROFILES), default=DEFAULT_PROFILE, help=f"distribution (default {DEFAULT_PROFILE})")
    g.add_argument("--first", type=int, default=0, help="index of the first scenario (default 0): extend a campaign")
    g.add_argument("--max-time", type=float, help="override every scenario's max_time (s), e.g. for a quick smoke test")
    g.add_argument("--sensors", choices=SENSOR_PROFILES, help="write a [sensors] table with this profile (default: none)")
    g.set_defaults(func=generate)

    r = sub.add_parser("run", help="run every scenario of DIR headless in lockstep")
    r.add_argument("dir", help="campaign folder (with scenarios/)")
    r.add_argument("--jobs", type=int, default=1, help="runs at a time on this machine (default 1)")
    r.add_argument("--resume", action="store_true", help="skip cases that already finished")
    r.add_argument("--ports", type=_ports, default=DEFAULT_PORTS,
                   help=f"router ports to pick free ones from (default {DEFAULT_PORTS[0]}-{DEFAULT_PORTS[1]})")
    r.add_argument("--max-wall", type=float, help="wall-clock limit of each run (s; default mobman run's)")
    r.add_argument("--dask", metavar="SCHEDULER_ADDRESS", help="hand the runs to this Dask distributed scheduler")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.set_defaults(func=run)

    s = sub.add_parser("report", help="success table, failure causes and plots of DIR: report.md, report.html, campaign.json")
    s.add_argument("dir", help="campaign folder")
    s.add_argument("--min-success", type=float, help="exit 1 when the success rate is below this fraction (0-1)")
    s.set_defaults(func=report)
