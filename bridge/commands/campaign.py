"""`tiltrotor campaign SPEC.yaml`: fly a campaign on Dask and write its Parquet results and report."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from bridge.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign",
        help="fly a campaign of seeded, perturbed flights on Dask (results.parquet and a report)",
        description="Fly every flight of a campaign file (missions x controllers x seeds x perturbation draws) "
        "on an embedded Dask LocalCluster or an external scheduler; write DIR/results.parquet and DIR/report/.",
    )
    p.add_argument("spec", help="campaign file (campaigns/*.yaml)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: campaign-results/<campaign name>)")
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help=f"embedded cluster: worker processes (default: the cores, {os.cpu_count()})",
    )
    p.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="submit to a running Dask scheduler (workers: `dask worker`)"
    )
    p.add_argument("--resume", action="store_true", help="fly only the flights missing from DIR")
    p.add_argument("--limit", type=int, metavar="N", help="only the first N flights (a smoke test)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def quiet_engine_logs() -> None:
    """Dask's start-up and shut-down chatter (INFO) off: its loggers at WARNING (distributed sets levels
    on several of its loggers when imported, so each is set)."""
    import distributed  # noqa: F401 - configures its loggers

    for name in list(logging.root.manager.loggerDict):
        if name == "distributed" or name.startswith("distributed."):
            logger = logging.getLogger(name)
            if logger.level < logging.WARNING:
                logger.setLevel(logging.WARNING)
    # "Worker process still alive after 4 s, killing": the nanny ending a worker busy in a flight (Ctrl-C)
    # or slow to exit on a loaded machine; expected, not a problem to report
    logging.getLogger("distributed.nanny").setLevel(logging.ERROR)


def run(args: argparse.Namespace) -> int:
    from bridge.campaign.run import RESULTS_FILE, RunOptions, outcome_counts, run_campaign
    from bridge.campaign.spec import load_campaign

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers: must be at least 1, got {args.workers}")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit: must be at least 1, got {args.limit}")
    if args.workers is not None and args.scheduler:
        raise UserError("--workers: the workers of --scheduler are started with `dask worker`; give one of the two")
    if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "ucx://", "inproc://")):
        raise UserError(f"--scheduler {args.scheduler!r}: expected an address like tcp://HOST:PORT")
    if not getattr(args, "verbose", False):
        quiet_engine_logs()
    campaign = load_campaign(args.spec)
    out = Path(args.out) if args.out else Path("campaign-results") / campaign.name
    options = RunOptions(out, args.workers, args.scheduler, args.resume, args.limit, progress=not args.quiet)
    summary = run_campaign(campaign, options)
    counts = outcome_counts(summary.rows)
    where = "interrupted" if summary.interrupted else "done"
    print(
        f"campaign {campaign.name}: {where}, {len(summary.rows)} of {summary.total} flights "
        f"({summary.flown} flown now, {summary.done_before} before); outcomes "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    )
    if summary.rows:
        print(f"results: {out / RESULTS_FILE}; report: {out / 'report' / 'report.md'}")
    if summary.interrupted:
        print(
            f"stopped; run again with --resume (--out {out}) to fly the {summary.total - len(summary.rows)} missing flights",
            file=sys.stderr,
        )
    return summary.exit_code
