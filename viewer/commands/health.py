"""`multinet-view health WORKSPACE`: the dataset health report as a table, or JSON."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from viewer.commands import CommandError

HELP = "report stills, jerks, gaps, label flicker and mode-vs-behaviour warnings per run"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("workspace", type=Path, metavar="WORKSPACE", help="a workspace folder (runs/)")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.add_argument("--findings", type=int, default=20, metavar="N",
                   help="findings listed per run in the table (default 20; --json lists all)")
    from viewer.cluster import add_ray_argument

    add_ray_argument(p)


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from tqdm import tqdm

    from multinet.health import finding_counts, mode_totals, thresholds
    from viewer.cluster import maybe_cluster
    from viewer.health_reports import HealthReports
    from viewer.store import RunStore
    from viewer.workspace import Workspace

    if not (args.workspace / "runs").is_dir():
        raise CommandError(f"{args.workspace} is not a workspace (no runs/ folder in it)")
    store = RunStore(Workspace(args.workspace.resolve()))  # read only: no folders are made
    with maybe_cluster(args) as cluster:
        if cluster is not None:
            reports, bad = on_cluster(cluster, store)
        else:
            with tqdm(desc="health", unit="step", disable=None) as bar:
                def progress(done: int, total: int) -> None:
                    bar.total = total
                    bar.n = done
                    bar.refresh()

                reports, bad = HealthReports(store).report(on_progress=progress)
    store.close()
    if args.json:
        print(json.dumps({
            "runs": [r.to_json() for r in reports],
            "modes": [asdict(m) for m in mode_totals(reports)],
            "counts": dict(finding_counts(reports)),
            "unreadable": [asdict(b) for b in bad],
            "thresholds": thresholds(),
        }, indent=1))
        return 0
    print(table(reports, bad, args.findings))
    return 0


def on_cluster(cluster, store) -> tuple[list, list]:  # noqa: ANN001 - a Cluster, a RunStore
    """The report as HealthReports makes it, each run's two halves a task: its histograms,
    then, against the others' total, its findings (no cache: one report per command)."""
    from multinet.health import add, run_histograms, run_report
    from viewer.health_reports import Unreadable

    names = store.names()
    paths = {n: str(store.path_of(n)) for n in names}
    hists, errors = {}, {}
    for i, h in cluster.map(_or_error, [(run_histograms, n, paths[n]) for n in names],
                            desc="health histograms"):
        (errors if isinstance(h, str) else hists)[names[i]] = h
    bad = [Unreadable(n, errors[n]) for n in names if n in errors]
    total: dict = {}
    for n in names:
        if n in hists:
            total = add(total, hists[n])
    wanted = [n for n in names if n in hists]
    units = [(n, paths[n], add(total, hists[n], -1.0)) for n in wanted]
    reports = dict(cluster.map(run_report, units, desc="health reports"))
    return [reports[i] for i in range(len(wanted))], bad


def _or_error(fn, *args):  # noqa: ANN001, ANN002, ANN202 - a unit and its arguments
    """fn(*args), or the reason a run could not be read (HealthReports' Unreadable)."""
    from multinet.runs import RunFormatError

    try:
        return fn(*args)
    except (RunFormatError, ValueError, OSError, KeyError) as e:
        return str(e)


def table(reports: list, bad: list, per_run: int) -> str:  # RunHealth, Unreadable
    """One line per run, its findings indented below it, then the totals per mode."""
    from multinet.health import mode_totals

    lines = [f"{'run':<40} {'time':>8} {'usable':>7} {'corr/min':>8} {'findings':>8}"]
    for r in reports:
        lines.append(f"{r.run[:40]:<40} {r.seconds:>7.1f}s {r.usable_moments:>7} "
                     f"{r.corrections_per_minute:>8.2f} {len(r.findings):>8}")
        for f in r.findings[:per_run]:
            lines.append(f"    {f.kind:<8} frames {f.start}-{f.stop - 1} ({f.mode}): {f.message}")
        if len(r.findings) > per_run:
            lines.append(f"    ... and {len(r.findings) - per_run} more (--json lists all)")
    for b in bad:
        lines.append(f"{b.run[:40]:<40} unreadable: {b.error}")
    lines.append("")
    lines.append(f"{'mode':<10} {'time':>8} {'usable':>7} {'corrected':>9} {'findings':>8}")
    for m in mode_totals(reports):
        lines.append(f"{m.mode:<10} {m.seconds:>7.1f}s {m.usable_moments:>7} "
                     f"{m.correction_seconds:>8.1f}s {m.findings:>8}")
    return "\n".join(lines)
