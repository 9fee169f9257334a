"""`benchtool sweep`: triggering rules x parameters x rates, each point a Monte Carlo batch over the inertia,
with the Pareto fronts and a campaign to fly (docs/sweep.md)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any

from benchtool.cli.common import UsageError, ensure_out_dir, make_parser, print_json, run_verb

RULE_CHOICES = ("periodic", "3.8", "3.12", "3.17", "3.18", "3.18-relative")


class _RuleAction(argparse.Action):
    """--rule R starts a rule; the --alpha / --delta-e that follow it belong to it."""

    def __call__(self, parser, namespace, values, option_string=None):
        grids = getattr(namespace, "grids", None) or []
        if option_string == "--rule":
            grids.append({"rule": values})
        else:
            if not grids:
                raise argparse.ArgumentError(self, "give --rule before its parameter")
            key = "alpha" if option_string == "--alpha" else "delta_e"
            if key in grids[-1]:
                raise argparse.ArgumentError(self, f"rule {grids[-1]['rule']} has two {option_string}")
            grids[-1][key] = values
        namespace.grids = grids


def _parser():
    p = make_parser("sweep", "triggering rules x parameters x rates, each a Monte Carlo batch over J")
    p.set_defaults(grids=[])
    p.add_argument("--scenario", default="stand-step", help="stand-step (default) or table3.2")
    p.add_argument("--rule", action=_RuleAction, help="a rule to sweep (repeat for several): "
                   + ", ".join(RULE_CHOICES))
    p.add_argument("--alpha", action=_RuleAction,
                   help="values of alpha for the preceding --rule (3.8, 3.17): START:STOP:COUNT, "
                   "log:START:STOP:COUNT or a,b,c")
    p.add_argument("--delta-e", action=_RuleAction, help="values of delta_e for the preceding --rule (3.18)")
    p.add_argument("--rate", default=None, help="sampling rates in Hz, a list or a grid (scenario default)")
    p.add_argument("--duration", type=float, default=None, help="simulated time in s (scenario default)")
    p.add_argument("--variant", default="corrected", help="corrected (default) or thesis")
    p.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per point (1000)")
    p.add_argument("--inertia-spread", type=float, default=0.1, help="|dJ_ij| <= spread J^_11 (0.1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the inertia draws, the same at every point")
    p.add_argument("--substeps", type=int, default=None, help="RK4 steps per sample (default: <= 1 ms)")
    p.add_argument("--jacobian-coords", default="decomposition", help="rule (3.17): decomposition|quaternion")
    p.add_argument("--out", required=False, default=None, help="output folder (finished points are kept)")
    p.add_argument("--memory", default="1GB", help="memory budget over all workers (1GB)")
    p.add_argument("--scheduler", default="local",
                   help="local (a Dask LocalCluster, one process per core; default), tcp://HOST:8786 (an "
                   "existing Dask cluster) or none (this process only)")
    p.add_argument("--workers", type=int, default=None, help="processes of the local cluster (cores)")
    p.add_argument("--suggest-campaign", type=int, default=None, metavar="N",
                   help="write campaign.toml: N points of the front for `benchtool step` (stand-step only)")
    p.add_argument("--json", action="store_true", help='print {"points": [...], "pareto": [...], ...}')
    return p


def _grids(args) -> list[Any]:
    from benchtool.sim.sweep import RULE_PARAMETER, RuleGrid, parse_values

    if not args.grids:
        raise UsageError("give at least one --rule (e.g. --rule 3.17 --alpha 0.02:0.5:12)")
    out = []
    for g in args.grids:
        rule = g["rule"]
        if rule not in RULE_CHOICES:
            raise UsageError(f"unknown rule {rule!r} (choose from {', '.join(RULE_CHOICES)})")
        param = RULE_PARAMETER[rule]
        for key in ("alpha", "delta_e"):
            if key in g and key != param:
                raise UsageError(f"rule {rule} has no {key.replace('_', '-')} (it uses "
                                 f"{param.replace('_', '-') if param else 'no parameter'})")
        if param is not None and param not in g:
            raise UsageError(f"rule {rule} needs --{param.replace('_', '-')} values after it")
        values: tuple[float, ...] = ()
        if param is not None:
            try:
                values = tuple(parse_values(g[param], f"--{param.replace('_', '-')}"))
            except ValueError as exc:
                raise UsageError(str(exc)) from None
            if param == "alpha" and not all(0.0 <= v < 1.0 for v in values):
                raise UsageError(f"--alpha values must lie in [0, 1[, got {g[param]}")
            if param == "delta_e" and not all(0.0 < v <= 1e100 for v in values):
                raise UsageError(f"--delta-e values must be > 0, got {g[param]}")
        out.append(RuleGrid(rule, values))
    return out


def _validate(args) -> None:
    if args.scenario not in ("table3.2", "stand-step"):
        raise UsageError(f"unknown scenario {args.scenario!r} (choose from table3.2, stand-step)")
    if args.variant not in ("corrected", "thesis"):
        raise UsageError(f"unknown variant {args.variant!r} (corrected or thesis)")
    if not args.out:
        raise UsageError("--out DIR is needed (the finished points are kept there)")
    if not 1 <= args.runs <= 10_000_000:
        raise UsageError(f"--runs must be 1-10000000, got {args.runs}")
    if not 0.0 <= args.inertia_spread <= 0.5:
        raise UsageError(f"--inertia-spread must lie in [0, 0.5], got {args.inertia_spread}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration must be > 0 s, got {args.duration}")
    if args.substeps is not None and not 1 <= args.substeps <= 1000:
        raise UsageError(f"--substeps must be 1-1000, got {args.substeps}")
    if args.jacobian_coords not in ("decomposition", "quaternion"):
        raise UsageError(f"unknown --jacobian-coords {args.jacobian_coords!r} (decomposition or quaternion)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.suggest_campaign is not None:
        if args.suggest_campaign < 1:
            raise UsageError(f"--suggest-campaign must be >= 1, got {args.suggest_campaign}")
        if args.scenario != "stand-step":
            raise UsageError("--suggest-campaign needs --scenario stand-step (a campaign flies the stand)")
    s = args.scheduler
    if not (s in ("local", "none") or s.startswith("tcp://") or s.startswith("tls://")):
        raise UsageError(f"--scheduler must be local, none or tcp://HOST:PORT, got {s!r}")


def _rates(args, default: float) -> list[float]:
    from benchtool.sim.sweep import parse_values

    if args.rate is None:
        return [default]
    try:
        rates = parse_values(args.rate, "--rate")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    bad = [r for r in rates if not 1 <= r <= 100_000]
    if bad:
        raise UsageError(f"--rate must be 1-100000 Hz, got {bad[0]:g}")
    return rates


def _executor(args, memory_bytes: int):
    """(map_fn or None, workers, description, close) for --scheduler."""
    if args.scheduler == "none":
        return None, 1, {"scheduler": "none", "workers": 1}, lambda: None
    try:
        from benchtool.sim.sweep_dask import connect
    except ImportError:
        if args.scheduler != "local":
            raise UsageError("--scheduler tcp://... needs Dask: pip install 'benchtool[sweep]'") from None
        print("benchtool sweep: Dask is not installed (pip install 'benchtool[sweep]'): running in this "
              "process only", file=sys.stderr)
        return None, 1, {"scheduler": "none", "workers": 1}, lambda: None
    workers = args.workers or os.cpu_count() or 1
    try:
        return connect(args.scheduler, workers, memory_bytes)
    except OSError as exc:
        raise UsageError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    def body() -> int:
        _validate(args)
        grids = _grids(args)
        from benchtool.sim.chunks import parse_memory
        from benchtool.sim.scenarios import RunSpec
        from benchtool.sim.sweep import build_points

        try:
            memory_bytes = parse_memory(args.memory)
        except ValueError as exc:
            raise UsageError(f"--{exc}") from None
        base = RunSpec(scenario=args.scenario, variant=args.variant, runs=args.runs,
                       duration_s=args.duration, inertia_spread=args.inertia_spread, seed=args.seed,
                       substeps=args.substeps, jacobian_coords=args.jacobian_coords).resolved()
        default_rate = 100.0 if args.scenario == "table3.2" else 50.0
        points = build_points(base, grids, _rates(args, default_rate))
        _check_sizes(points, memory_bytes, 1)
        out = Path(args.out)
        ensure_out_dir(out)
        map_fn, workers, execution, close = _executor(args, memory_bytes)
        try:
            _check_sizes(points, memory_bytes, workers)  # each worker gets memory / workers
            result = _run(args, points, out, memory_bytes, map_fn, workers, execution)
        finally:
            close()
        if args.json:
            print_json(result)
        else:
            _print_human(result)
        return 0

    return run_verb("sweep", body)


def _check_sizes(points, memory_bytes: int, workers: int) -> None:
    from benchtool.sim.chunks import chunk_runs
    from benchtool.sim.core import default_substeps

    for s in points:
        samples = round(s.rate_hz * s.duration_s)
        if samples < 1:
            raise UsageError(f"--duration {s.duration_s:g} s is shorter than one sample at {s.rate_hz:g} Hz")
        if samples * (s.substeps or default_substeps(s.rate_hz)) > 50_000_000:
            raise UsageError(f"{samples:,} samples at {s.rate_hz:g} Hz: more than 50,000,000 RK4 steps a run")
        try:
            chunk_runs(s, memory_bytes, keep_series=0, workers=workers)
        except ValueError as exc:
            raise UsageError(f"--{exc} ({workers} worker(s) share the budget)") from None


def _run(args, points, out: Path, memory_bytes: int, map_fn, workers: int, execution: dict) -> dict:
    from benchtool.provenance import provenance
    from benchtool.sim import pareto
    from benchtool.sim.chunks import engine_for
    from benchtool.sim.scenarios import STAND_J1, STAND_J2
    from benchtool.sim.sweep import clean, points_table, run_sweep, runs_frame
    from benchtool.sim.sweep_output import fronts_frame, plot_fronts, plot_update_share, write_table

    # the engine this process would use; the workers of a remote cluster pick their own the same way
    execution = {**execution, "engine": "+".join(sorted({engine_for(p) for p in points}))}
    show = sys.stderr.isatty() and not args.json
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(points), unit="point", file=sys.stderr, leave=False)
    try:
        columns, computed = run_sweep(points, out, memory_bytes=memory_bytes, workers=workers,
                                      map_fn=map_fn, progress=(lambda s: bar.update(1)) if bar else None)
    finally:
        if bar is not None:
            bar.close()
    rows = points_table(points, columns)
    all_fronts = pareto.fronts(rows)
    pareto.mark_fronts(rows, all_fronts)
    thesis = pareto.thesis_cost(rows)
    import pandas as pd

    header = provenance("sweep", scenario=args.scenario, variant=args.variant, runs=args.runs,
                        inertia_spread=args.inertia_spread, seed=args.seed, points=len(points),
                        memory_budget_bytes=memory_bytes, execution=execution)
    files: dict[str, Any] = {
        "points": write_table(pd.DataFrame(rows), out / "points", header),
        "runs": write_table(runs_frame(points, columns), out / "runs", header),
        "pareto": write_table(fronts_frame(all_fronts), out / "pareto", header),
        "pareto_png": str(plot_fronts(rows, all_fronts, out / "pareto.png")),
        "update_share_png": str(plot_update_share(rows, out / "update_share.png")),
    }
    result: dict[str, Any] = {
        "points": rows,
        "pareto": all_fronts,
        "thesis_choices": thesis,
        "computed": len(computed),
        "reused": len(points) - len(computed),
        "execution": execution,
        "files": files,
    }
    if args.suggest_campaign:
        rate = 50.0 if any(r["rate_hz"] == 50.0 for r in rows) else rows[0]["rate_hz"]
        picks = pareto.pick_campaign_points(rows, args.suggest_campaign, rate)
        text = pareto.campaign_toml(rows, picks, name=f"sweep-{out.name}".replace(" ", "_"), rate_hz=rate,
                                    sweep_dir=str(out), J1=STAND_J1, J2=STAND_J2)
        (out / "campaign.toml").write_text(text, encoding="utf-8")
        files["campaign"] = str(out / "campaign.toml")
        result["campaign"] = {"path": files["campaign"], "rate_hz": rate,
                              "points": [p["point_id"] for p in picks]}
    import json

    (out / "sweep.json").write_text(json.dumps(clean({"provenance": header, **result}), indent=1,
                                               default=str), encoding="utf-8")
    files["json"] = str(out / "sweep.json")
    return clean(result)


def _print_human(r: dict[str, Any]) -> None:
    print(f"{len(r['points'])} points ({r['computed']} computed, {r['reused']} kept from an earlier run), "
          f"scheduler {r['execution']['scheduler']} with {r['execution']['workers']} worker(s)")
    for f in r["pareto"]:
        if f["scope"] == "all":
            names = ", ".join(_label(p) for p in f["points"])
            print(f"  front {f['objective']:>8} at {f['rate_hz']:g} Hz: {names}")
    for t in r["thesis_choices"]:
        param = "alpha" if "alpha" in t else "delta_e"
        line = (f"  thesis {t['rule']} {param}={t[param]:g} at {t['rate_hz']:g} Hz: "
                f"{_num(t['updates_mean'], 1)} updates, settling {_num(t['settling_time_s_mean'], 3)} s")
        saved = t.get("updates_saved_at_settling")
        if t.get("on_settling_front"):
            line += "; on the front"
        elif saved is not None and saved > 0:
            line += f"; the front settles as fast with {_num(saved, 1)} fewer updates"
        elif t.get("best_settling_at_updates"):
            gained = _num(t.get("settling_gained_at_updates"), 3)
            line += f"; the front settles {gained} s sooner with no more updates"
        else:
            line += f"; not every run settles ({_num(100 * t['settled_share'], 0)} %)"
        print(line)
    for kind, value in r["files"].items():
        if isinstance(value, dict):
            value = ", ".join(v for v in value.values() if v)
        print(f"  wrote {kind}: {value}")


def _label(p: dict[str, Any]) -> str:
    for key in ("alpha", "delta_e"):
        if key in p:
            return f"{p['rule']} {key}={p[key]:g}"
    return p["rule"]


def _num(v: Any, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"
