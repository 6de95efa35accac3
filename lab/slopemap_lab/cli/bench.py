"""`slopemap bench`: run the benchmark suites (:mod:`slopemap_lab.bench`) and print a table (or JSON)."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import json
import sys

from slopemap.cli.numbers import output_file
from slopemap.cli.signals import interrupt_on_signals

#: suite name -> module exposing ``run(*, quick: bool) -> list[Result]``
SUITES = {
    "core": "slopemap_lab.bench.core",
    "wire": "slopemap_lab.bench.wire",
    "service": "slopemap_lab.bench.service",
    "accuracy": "slopemap_lab.bench.accuracy",
    "vegetation": "slopemap_lab.bench.vegetation",
    "segmentation": "slopemap_lab.bench.segmentation",
}


#: the one-line help of the subcommand
HELP = "benchmarks that print numbers"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("suites", nargs="*", metavar="SUITE",
                        help=f"suites to run (default: all of {', '.join(SUITES)})")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON ('-' for stdout only): "
                                                      "an object of the run's environment (CPU, cores, "
                                                      "library versions, thread settings) and its results")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller loads (smoke run)")
    parser.add_argument("--case", action="append", metavar="NAME", help="only this case of the suites that "
                                                                         "have cases (service: start, latency, "
                                                                         "sustained, two_raw); repeatable")
    parser.add_argument("--plots", metavar="DIR", help="write the suites' plots into DIR (vegetation: "
                                                      "vegetation-tradeoff.png)")


def _fmt(value: float | None, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


class _UsageError(Exception):
    """A flag the suites cannot take (an unknown case)."""


def _run_suites(args: argparse.Namespace) -> list:
    results = []
    for suite in args.suites or list(SUITES):
        try:
            module = importlib.import_module(SUITES[suite])
        except ModuleNotFoundError as exc:
            if exc.name != SUITES[suite]:
                raise
            print(f"[bench] suite {suite!r} not available in this build", file=sys.stderr)
            continue
        print(f"[bench] running {suite} ...", file=sys.stderr, flush=True)
        params = inspect.signature(module.run).parameters
        kwargs = {}
        if args.plots and "plots" in params:
            kwargs["plots"] = args.plots
        if args.case and "cases" in params:
            unknown = [c for c in args.case if c not in module.CASES]
            if unknown:
                raise _UsageError(f"suite {suite!r} has no case {unknown[0]!r}; choose from {', '.join(module.CASES)}")
            kwargs["cases"] = args.case
        results.extend(module.run(quick=args.quick, **kwargs))
    return results


def run(args: argparse.Namespace) -> int:
    try:
        output_file("--json", args.json, (".json",))
    except ValueError as exc:
        print(f"slopemap bench: {exc}", file=sys.stderr)
        return 2
    unknown = [s for s in args.suites if s not in SUITES]
    if unknown:
        print(f"slopemap bench: unknown suite {unknown[0]!r}; choose from {', '.join(SUITES)}", file=sys.stderr)
        return 2
    from slopemap_lab.bench.common import environment, environment_lines

    env = environment()
    # Every run says on what it ran; on stderr when stdout is the JSON alone.
    print("\n".join(environment_lines(env)), file=sys.stderr if args.json == "-" else sys.stdout, flush=True)
    try:
        with interrupt_on_signals():  # SIGTERM or SIGHUP as Ctrl-C: a suite's service stops with the bench
            results = _run_suites(args)
    except KeyboardInterrupt:
        print("[bench] interrupted", file=sys.stderr)
        return 130
    except _UsageError as exc:
        print(f"slopemap bench: {exc}", file=sys.stderr)
        return 2
    if args.json != "-":
        print(f"{'benchmark':<52} {'median ms':>10} {'p95 ms':>9} {'ratio':>7}  baseline / target / extra")
        for r in results:
            tail = " ".join(filter(None, [f"x {r.baseline}" if r.baseline else "", r.target,
                                          " ".join(f"{k}={v}" for k, v in r.extra.items())]))
            print(f"{r.name:<52} {_fmt(r.median_ms):>10} {_fmt(r.p95_ms):>9} {_fmt(r.ratio, '.2f'):>7}  {tail}")
    if args.json:
        text = json.dumps({"environment": env, "results": [dataclasses.asdict(r) for r in results]}, indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
    return 0
