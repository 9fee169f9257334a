"""`benchtool simulate`: the controller and its triggering rules offline (thesis ch. 3), single or batched."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from benchtool.cli.common import UsageError, ensure_out_dir, make_parser, print_json, run_verb

RULE_CHOICES = ("periodic", "3.8", "3.12", "3.17", "3.18", "3.18-relative")
SCENARIO_CHOICES = ("table3.2", "stand-step")
VARIANT_CHOICES = ("corrected", "thesis")


def _parser():
    p = make_parser("simulate", "simulate the saturating controller and a triggering rule (thesis ch. 3)")
    p.add_argument("--scenario", default="table3.2", help="table3.2 (default) or stand-step")
    p.add_argument(
        "--rule", default="periodic", help="periodic (default), 3.8, 3.12, 3.17, 3.18, 3.18-relative"
    )
    p.add_argument("--alpha", type=float, default=0.1, help="alpha of rules (3.8)/(3.17), in ]0, 1[ (0.1)")
    p.add_argument("--delta-e", type=float, default=0.1, help="delta_e of rule (3.18), > 0 (0.1)")
    p.add_argument("--relative", action="store_true", help="rule (3.18) relative: ||e|| > delta_e ||x_k||")
    p.add_argument("--rate", type=float, default=None, help="sampling frequency in Hz (100; stand-step 50)")
    p.add_argument("--duration", type=float, default=None, help="simulated time in s (2.5; stand-step 5)")
    p.add_argument("--variant", default="corrected", help="corrected (default) or thesis")
    p.add_argument(
        "--runs", type=int, default=1, help="number of runs, simulated in chunks that fit --memory (1)"
    )
    p.add_argument(
        "--memory", default="1GB", help="memory budget of a --runs batch, e.g. 512MB, 4GB (1GB)"
    )
    p.add_argument(
        "--keep-series",
        type=int,
        default=1,
        help="with --runs: keep the time series of runs 0..K-1 only (1; the files show run 0)",
    )
    p.add_argument(
        "--inertia-spread",
        type=float,
        default=None,
        help="|dJ_ij| <= spread J^_11 per perturbed run (default 0.1 when --runs > 1; run 0 is J^)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the inertia perturbations (0)")
    p.add_argument("--substeps", type=int, default=None, help="RK4 steps per sample (default: steps <= 1 ms)")
    p.add_argument(
        "--jacobian-coords",
        default="decomposition",
        help="coordinates of rule (3.17)'s linearisation: decomposition (Appendix A, default) or quaternion",
    )
    p.add_argument(
        "--initial-state",
        default="printed",
        help="table3.2: the printed q0 (default) or the stated angles phi0 = 170, theta0 = 10 deg "
        "(docs/table-3-2.md)",
    )
    p.add_argument("--out", default=None, help="folder for the figure (PNG), time series (CSV) and summary")
    p.add_argument(
        "--table", action="store_true", help="recompute Table 3.2 (both variants) beside the thesis's"
    )
    p.add_argument(
        "--figures",
        action="store_true",
        help="also write the thesis's section-3.3 report into --out: figures 3.1-3.5 and Table 3.2",
    )
    p.add_argument("--fast", action="store_true", help="with --figures: 100 Hz, one RK4 step per sample")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _validate(args) -> None:
    if args.scenario not in SCENARIO_CHOICES:
        raise UsageError(f"unknown scenario {args.scenario!r} (choose from {', '.join(SCENARIO_CHOICES)})")
    if args.rule not in RULE_CHOICES:
        raise UsageError(f"unknown rule {args.rule!r} (choose from {', '.join(RULE_CHOICES)})")
    if args.variant not in VARIANT_CHOICES:
        raise UsageError(f"unknown variant {args.variant!r} (choose from {', '.join(VARIANT_CHOICES)})")
    if not (0.0 < args.alpha < 1.0):
        raise UsageError(f"--alpha must lie in ]0, 1[, got {args.alpha}")
    if not (args.delta_e > 0 and math.isfinite(args.delta_e)):
        raise UsageError(f"--delta-e must be > 0, got {args.delta_e}")
    if args.rate is not None and not (args.rate > 0 and math.isfinite(args.rate)):
        raise UsageError(f"--rate must be a positive frequency in Hz, got {args.rate}")
    if args.rate is not None and not 1 <= args.rate <= 100_000:  # a control loop's sampling frequency
        raise UsageError(f"--rate must be 1-100000 Hz, got {args.rate:g}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration must be > 0 s, got {args.duration}")
    if not (args.delta_e <= 1e100):  # squared in rule (3.18): past ~1e154 it overflows
        raise UsageError(f"--delta-e must be <= 1e100, got {args.delta_e:g}")
    if args.runs < 1:
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.inertia_spread is not None and not (0.0 <= args.inertia_spread <= 0.5):
        raise UsageError(f"--inertia-spread must lie in [0, 0.5], got {args.inertia_spread}")
    if args.substeps is not None and not 1 <= args.substeps <= 1000:
        raise UsageError(f"--substeps must be 1-1000, got {args.substeps}")
    if args.jacobian_coords not in ("decomposition", "quaternion"):
        raise UsageError(f"unknown --jacobian-coords {args.jacobian_coords!r} (decomposition or quaternion)")
    if (args.figures or args.fast) and not args.out:
        raise UsageError("--figures and --fast need --out DIR")
    if args.initial_state not in ("printed", "angles"):
        raise UsageError(f"unknown --initial-state {args.initial_state!r} (printed or angles)")
    if args.keep_series < 1:
        raise UsageError(f"--keep-series must be >= 1, got {args.keep_series}")
    from benchtool.sim.chunks import parse_memory

    try:
        args.memory_bytes = parse_memory(args.memory)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    if args.initial_state != "printed" and args.scenario != "table3.2" and not args.table:
        raise UsageError("--initial-state applies to the table3.2 scenario only")


#: samples one run may record (its time series are kept in memory: ~0.3 GB at this size)
MAX_RUN_SAMPLES = 2_000_000
#: RK4 steps (samples x substeps) one run may take
MAX_RK4_STEPS = 50_000_000


def _validate_resolved(spec, args) -> None:
    samples = round(spec.rate_hz * spec.duration_s)
    if samples < 1:
        raise UsageError(f"--duration {spec.duration_s:g} s is shorter than one sample at "
                         f"{spec.rate_hz:g} Hz")
    kept = min(args.keep_series, spec.runs)
    if samples * kept > MAX_RUN_SAMPLES:
        raise UsageError(
            f"{spec.rate_hz:g} Hz x {spec.duration_s:g} s x {kept} kept series = {samples * kept:,} "
            f"samples: more than the series may hold ({MAX_RUN_SAMPLES:,}); lower --rate, --duration or "
            "--keep-series"
        )
    from benchtool.sim.core import default_substeps

    substeps = spec.substeps or default_substeps(spec.rate_hz)
    if samples * substeps > MAX_RK4_STEPS:
        raise UsageError(f"{samples:,} samples x {substeps} RK4 steps each: more than "
                         f"{MAX_RK4_STEPS:,} steps a run; lower --duration or --substeps")
    if spec.runs > 1:
        from benchtool.sim.chunks import chunk_runs

        try:
            chunk_runs(spec, args.memory_bytes, kept)
        except ValueError as exc:
            raise UsageError(f"--{exc}") from None


def _progress(total: int, enabled: bool, unit: str = "sample"):
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None, None
    bar = tqdm(total=total, unit=unit, file=sys.stderr, disable=not enabled, leave=False)
    return bar, bar.update


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return run_verb("simulate", lambda: _simulate(args))


def _simulate(args) -> int:
    """The verb's body (run_verb turns its errors into one line): simulate, then the table, files, print."""
    _validate(args)
    spec = _resolved_spec(args)
    show = sys.stderr.isatty() and not args.json
    if spec.runs > 1:
        result, _, single = _run_batch(spec, args, show)
    else:
        result, single = _run_one(spec, show)
    if args.table:
        _add_table(result, spec, show)
    if args.out:
        _write_outputs(Path(args.out), result, spec, single, args)
    if args.json:
        print_json(result)
    else:
        _print_human(result)
    return 0


def _resolved_spec(args):
    """The RunSpec of the arguments, resolved (a scenario's defaults filled in) and checked."""
    from benchtool.sim.scenarios import RunSpec

    spec = RunSpec(
        scenario=args.scenario,
        rule=args.rule,
        alpha=args.alpha,
        delta_e=args.delta_e,
        relative=args.relative or args.rule == "3.18-relative",
        rate_hz=args.rate,
        duration_s=args.duration,
        variant=args.variant,
        runs=args.runs,
        inertia_spread=args.inertia_spread,
        seed=args.seed,
        substeps=args.substeps,
        jacobian_coords=args.jacobian_coords,
        initial_state=args.initial_state,
    )
    try:
        spec = spec.resolved()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _validate_resolved(spec, args)
    return spec


def _run_one(spec, show: bool):
    """One run: (its result, the run)."""
    from benchtool.sim.core import summary
    from benchtool.sim.scenarios import run

    bar, tick = _progress(int(round(spec.rate_hz * spec.duration_s)), show)
    try:
        single = run(spec, progress=tick)
    finally:
        if bar is not None:
            bar.close()
    result = _head(spec)
    result.update(summary(single))
    return result, single


def _add_table(result: dict[str, Any], spec, show: bool) -> None:
    """--table: Table 3.2 recomputed (4 rules x 2 variants at 100 Hz and 1 kHz, 2.5 s each) into result."""
    from benchtool.sim.scenarios import format_table, table_3_2

    bar, tick = _progress(4 * 2 * (250 + 2500), show)
    try:
        rows = table_3_2(
            jacobian_coords=spec.jacobian_coords, initial_state=spec.initial_state, progress=tick
        )
    finally:
        if bar is not None:
            bar.close()
    result["table"] = rows
    result["table_markdown"] = format_table(rows)


def _write_outputs(out: Path, result: dict[str, Any], spec, single, args) -> None:
    """--out: the run's figure, time series and summary (and the table, and --figures' report); their
    paths into result["files"]."""
    from benchtool.sim.figures import plot_run
    from benchtool.sim.report import run_provenance, write_timeseries_csv

    ensure_out_dir(out)
    stem = f"{spec.scenario}_{spec.rule}_{spec.variant}_{int(spec.rate_hz)}Hz"
    title = f"{spec.scenario}, rule {spec.rule}, {spec.variant}, {spec.rate_hz:g} Hz"
    png = plot_run(single, out / f"{stem}.png", title)
    header = run_provenance(spec, single, summary={k: result[k] for k in ("updates", "samples")})
    csv = write_timeseries_csv(single.to_frame(), out / f"{stem}.csv", header)
    files = {"png": str(png), "csv": str(csv)}
    if args.table:
        (out / "table-3-2.md").write_text(result["table_markdown"] + "\n", encoding="utf-8")
        files["table"] = str(out / "table-3-2.md")
    (out / f"{stem}.json").write_text(
        json.dumps({**header, "result": result}, indent=1, default=str), encoding="utf-8"
    )
    result["files"] = files
    if args.figures:
        from benchtool.sim.report import simulation_report

        rep = simulation_report(out, fast=args.fast, variant=spec.variant)
        files["figures"] = {name: fig["png"] for name, fig in rep["figures"].items()}
        files["report_table"] = str(out / "table-3-2.md")
        if "table" not in result:
            result["table"] = rep["table"]


def _head(spec) -> dict[str, Any]:
    return {
        "scenario": spec.scenario,
        "rule": spec.rule,
        "variant": spec.variant,
        "rate_hz": spec.rate_hz,
        "duration_s": spec.duration_s,
    }


#: up to this many runs, --json also lists every run's metrics (per_run)
MAX_PER_RUN_LISTED = 1000


def _run_batch(spec, args, show: bool):
    """spec.runs runs in memory-sized chunks (benchtool.sim.chunks): run 0's summary, the streamed stats."""
    import numpy as np

    from benchtool.sim.chunks import METRICS, run_batched
    from benchtool.sim.core import summary

    bar, tick = _progress(spec.runs, show, unit="run")
    try:
        batch = run_batched(spec, memory_bytes=args.memory_bytes,
                            keep_series=min(args.keep_series, spec.runs), progress=tick)
    finally:
        if bar is not None:
            bar.close()
    series = batch.series
    single = series.run(0)
    result = _head(spec)
    result.update(summary(single))
    result["runs"] = spec.runs
    result["inertia_spread"] = spec.inertia_spread
    result["stats"] = batch.stats.result()
    result["chunks"] = {"runs_per_chunk": batch.chunk_size, "count": batch.chunks,
                        "memory_budget_bytes": args.memory_bytes, "kept_series": series.phi.shape[1],
                        "engine": batch.extra["engine"]}
    if spec.runs <= MAX_PER_RUN_LISTED:
        result["per_run"] = {
            k: [None if not np.isfinite(v) else (int(v) if k == "updates" else float(v))
                for v in batch.stats.column(k)]
            for k in METRICS
        }
    return result, series, single


def _fmt(v: Any, unit: str = "", digits: int = 3) -> str:
    if v is None:
        return "never"
    return f"{v:.{digits}f}{unit}" if isinstance(v, float) else f"{v}{unit}"


def _print_human(r: dict[str, Any]) -> None:
    print(
        f"{r['scenario']}, rule {r['rule']}, {r['variant']} variant, "
        f"{r['rate_hz']:g} Hz, {r['duration_s']:g} s"
    )
    print(f"  updates          {r['updates']} of {r['samples']} samples ({100 * r['update_ratio']:.1f} %)")
    print(
        f"  settling time    {_fmt(r['settling_time_s'], ' s')} "
        f"(phi < 1 deg from {_fmt(r['phi_settling_time_s'], ' s')})"
    )
    print(f"  max V-dot        {r['max_vdot']:.4g} W")
    print(f"  final phi/theta  {r['final_phi_deg']:.4f} / {r['final_theta_deg']:.4f} deg")
    if "stats" in r:
        u, st = r["stats"]["updates"], r["stats"]["settling_time_s"]
        print(
            f"  {r['runs']} runs (spread {r['inertia_spread']:g}): updates mean {u['mean']:.1f}, "
            f"std {u['std']:.1f}, min {u['min']:.0f}, p5 {u['p5']:.0f}, p95 {u['p95']:.0f}, "
            f"max {u['max']:.0f}"
        )
        if st["n"]:
            print(f"  settling time    mean {st['mean']:.3f} s, p95 {st['p95']:.3f} s "
                  f"({st['n']} of {r['runs']} runs settle)")
        else:
            print("  settling time    no run settles")
    if "table_markdown" in r:
        print()
        print(r["table_markdown"])
    if "files" in r:
        for kind, path in r["files"].items():
            print(f"  wrote {kind}: {path}")
