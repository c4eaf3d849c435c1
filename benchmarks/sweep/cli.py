"""``puma560 sweep``: its options and its main (see :mod:`benchmarks.sweep`)."""

from __future__ import annotations

import argparse
import os

HELP = "Monte Carlo robustness sweep of policies over fault/disturbance scenarios (local pool or Ray)"

__all__ = ["HELP", "add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policies", required=True,
                        help="comma-separated policy specs, e.g. pid,nftsmc,afismc_do or examples.my_controller:make")
    from puma560.benchmarks.policies import add_policy_options

    add_policy_options(parser)
    parser.add_argument("--n", type=int, required=True, help="number of scenarios")
    parser.add_argument("--scenarios", help="YAML distribution overrides (default: benchmarks/scenarios_default.yaml)")
    parser.add_argument("--duration", type=float, default=10.0, help="episode length, s (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="sweep seed (default 0)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="process pool or Ray (default local)")
    parser.add_argument("--ray-address", help="address of a running Ray cluster (default: start a local Ray)")
    parser.add_argument("--workers", type=int, help="worker processes / local Ray CPUs (default: all cores)")
    parser.add_argument("--out", default="results/sweep", help="output folder (default results/sweep)")
    parser.add_argument("--single-process-tasks", type=int, default=None,
                        help="run this many tasks on one process first to measure the single-process rate "
                             "(default: one per policy when workers > 1)")
    parser.add_argument("--success-rmse", type=float, default=None,
                        help="success threshold on the mean joint RMSE, rad (default 0.05)")
    from puma560.benchmarks.cli import add_progress_argument

    add_progress_argument(parser, default=True)


def main(args: argparse.Namespace) -> int:
    from puma560.benchmarks.policies import policy_run_args

    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    single = args.single_process_tasks
    if single is None:
        single = len([p for p in args.policies.split(",") if p.strip()]) if workers > 1 else 0
    from .run import run_sweep

    try:
        summary = run_sweep(args.policies, args.n, out=args.out, scenarios=args.scenarios, duration=args.duration,
                            seed=args.seed, backend=args.backend, workers=workers, ray_address=args.ray_address,
                            single_process_tasks=single, progress=args.progress,
                            success_rmse=args.success_rmse, **policy_run_args(args))
    except KeyboardInterrupt:
        import sys

        print(f"puma560 sweep: interrupted; the finished runs are in {args.out}/results.csv, "
              "rerun the same command to resume", file=sys.stderr)
        return 130
    tp = summary["throughput"]
    print(f"{summary['n_new']} runs done now, {summary['n_skipped']} skipped (already in {args.out}/results.csv)")
    if tp["steps_per_s"]:
        line = f"throughput: {tp['steps_per_s']:,.0f} closed-loop steps/s over the sweep ({tp['backend']}, {tp['workers']} workers)"
        if "speedup_parallel_over_single" in tp:
            line += (f"; single process {tp['single_process']['steps_per_s']:,.0f} steps/s, parallel phase "
                     f"{tp['parallel_phase']['steps_per_s']:,.0f} steps/s = {tp['speedup_parallel_over_single']:.2f}x")
        print(line)
    print(f"report: {summary['report']}")
    return 0
