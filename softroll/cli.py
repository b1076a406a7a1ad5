"""The ``softroll`` command line: one subcommand per job, each calling one library function.

Exit codes: 0 success, 1 a check failed or a solver did not converge, 2 bad usage or invalid parameters.
"""
from __future__ import annotations

import argparse
import os
import sys
from dataclasses import fields, replace
from pathlib import Path

from cosim import ALGORITHMS
from softlayer import ContactParameters, LayerParameters
from softlayer.interface import ConvergenceError

from .scenarios import (CONVERGENCE_STEPS, CONVERGENCE_STOP_TIME, COSIM_STEP, DEFAULT_ALGORITHM, DISC_RADIUS, ENERGY_MAX_STEPS, ENERGY_TOLERANCE,
                        ITERATIVE_TOLERANCE, RollConfig, SettleConfig)

__all__ = ["build_parser", "main"]

_ROLL, _SETTLE = RollConfig(), SettleConfig()
_ENERGY_TOL = f"{ENERGY_TOLERANCE:g} (step / {COSIM_STEP['energy'] * 1e3:g} ms)^2"


def _parse_overrides(items: list[str]) -> dict[str, dict]:
    """``--set name=value`` for any LayerParameters or ContactParameters field."""
    groups = {"layer": {f.name: f for f in fields(LayerParameters)},
              "contact": {f.name: f for f in fields(ContactParameters)}}
    out: dict[str, dict] = {"layer": {}, "contact": {}}
    for item in items:
        name, sep, text = item.partition("=")
        group = next((g for g, fs in groups.items() if name in fs), None)
        if not sep or group is None:
            known = ", ".join(sorted(groups["layer"]) + sorted(groups["contact"]))
            raise ValueError(f"--set expects NAME=VALUE with NAME one of: {known}; got {item!r}")
        kind = type(groups[group][name].default)
        if kind is bool:
            value = text.lower() in ("1", "true", "yes", "on")
        elif kind is int:
            value = int(text)
        else:
            value = float(text)
        out[group][name] = value
    return out


def _parameters(args) -> tuple[LayerParameters, ContactParameters]:
    overrides = _parse_overrides(args.set or [])
    layer = replace(LayerParameters(), **overrides["layer"])
    if getattr(args, "width", None) is not None:
        layer = replace(layer, width=args.width)
    return layer, replace(ContactParameters(), **overrides["contact"])


def _write_json(data: dict, target: str | None) -> None:
    from .output import write_json

    write_json(data, target)


class _Progress:
    """A tqdm bar over simulated time on stderr; silent with --quiet."""

    def __init__(self, args, total: float, label: str):
        self.bar = None
        if not getattr(args, "quiet", False):
            from tqdm import tqdm

            self.bar = tqdm(total=round(total, 6), desc=label, unit="s", file=sys.stderr, mininterval=0.25,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3f}/{total:.3f} s sim [{elapsed}<{remaining}]")
        self.done = 0.0

    def __call__(self, t: float, total: float) -> None:
        if self.bar is not None and (t - self.done >= 0.01 * total or t >= total - 1e-9):
            self.bar.update(round(t - self.done, 6))
            self.done = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _say(args, text: str) -> None:
    """Human-readable output, silenced when the JSON goes to stdout."""
    if getattr(args, "json", None) != "-":
        print(text)


def cmd_table1(args) -> int:
    from .figures import plot_fig5
    from .scenarios import Table1Config
    from .table1 import format_table1, run_table1

    layer, contact = _parameters(args)
    result = run_table1(Table1Config(layer, contact, args.radius))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_fig5(result, out / "fig5_force_deformation.png")
    _say(args, format_table1(result))
    _say(args, f"penetration of the penalty springs at {result.rows[-1].force_N:.1f} N: "
               f"{result.penetration_mm*1e3:.2f} um; wall time {result.wall_s:.2f} s\nFig. 5: {fig}")
    _write_json(result, args.json)
    return 0


def cmd_calibrate(args) -> int:
    from softlayer import calibrate_width

    layer, contact = _parameters(args)
    result = calibrate_width(args.radius, layer, contact)
    data = {"radius_m": result.radius, "width_m": result.width, "width_sqrt_radius_m1_5": result.width_sqrt_radius,
            "rms_rel_err": result.rms_rel_err, "max_rel_err": result.max_rel_err,
            "model_mm": result.model_mm.tolist(), "rel_err": result.rel_err.tolist(),
            "evaluations": result.evaluations}
    _say(args, f"R = {result.radius:g} m: least-squares fit of Table I gives b = {result.width:.5f} m "
               f"(b sqrt(R) = {result.width_sqrt_radius:.4e} m^1.5) after {result.evaluations} evaluations\n"
               f"RMS relative error {result.rms_rel_err*100:.2f} %, max {result.max_rel_err*100:.2f} %")
    _write_json(data, args.json)
    return 0


def cmd_settle(args) -> int:
    from .figures import plot_settle
    from .settle import run_settle

    layer, contact = _parameters(args)
    config = SettleConfig(weight=args.weight, x=args.x, duration=args.duration, step=args.step, layer=layer,
                          contact=contact, radius=args.radius)
    progress = _Progress(args, config.duration, "settle")
    try:
        result = run_settle(config, progress)
    finally:
        progress.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_settle(result, out / "settle_sinkage.png")
    summary = {"weight_N": result.weight_N, "settled_mm": result.settled_mm, "static_mm": result.static_mm,
               "rel_diff": result.rel_diff, "wall_s": result.wall_s}
    _say(args, f"disc of {result.weight_N:.2f} N settled to {result.settled_mm:.4f} mm after "
               f"{config.duration:g} s; static solver {result.static_mm:.4f} mm "
               f"(difference {result.rel_diff*100:+.3f} %); wall {result.wall_s:.2f} s\nplot: {fig}")
    _write_json(summary, args.json)
    return 0


def _roll_config(args) -> RollConfig:
    from disc import DiscParameters

    layer, contact = _parameters(args)
    return RollConfig(layer=layer, contact=contact, disc=DiscParameters(mass=args.mass, radius=args.radius),
                      x0=args.x0, travel=args.travel, duration=args.move_time, t_start=args.t_start,
                      stop_time=args.stop_time, kp=args.kp, kd=args.kd,
                      **({"step": args.step} if args.step is not None and args.engine == "reference" else {}))


def cmd_roll(args) -> int:
    from .output import roll_summary, write_roll_outputs

    config = _roll_config(args)
    out = Path(args.out)
    progress = _Progress(args, config.stop_time, f"roll ({args.engine})")
    try:
        if args.engine == "reference":
            from .run_reference import run_reference

            result = run_reference(config, progress)
            extra_json = {}
        else:
            from .report import run_cosim_against_reference

            progress.close()
            result, _, extra_json = run_cosim_against_reference(
                config, args.algorithm, args.step, args.tolerance, out,
                lambda total, label: _Progress(args, total, label))
    finally:
        progress.close()
    paths = write_roll_outputs(result, out, prefix=f"roll_{args.engine}", animate=not args.no_animation)
    summary = roll_summary(result, str(paths["csv"]))
    summary.update(extra_json)
    f = summary["final"]
    _say(args, f"Case 2 ({args.engine}, {summary['algorithm']}): {config.stop_time:g} s simulated in "
               f"{summary['wall_s']:.2f} s wall, {summary['steps']} steps\n"
               f"final x = {f['x_m']:.6f} m, theta = {f['theta_rad']:.4f} rad, sinkage = {f['sinkage_mm']:.4f} mm; "
               f"max tracking error {summary['controller']['max_tracking_error_m']*1e3:.3f} mm\n"
               f"energy: input {summary['energy']['input_work_J']:.5f} J, residual "
               f"{summary['energy']['residual_rel']*100:.3f} % of it")
    if "vs_reference" in summary:
        e = summary["vs_reference"]
        _say(args, f"against the reference: x {e['x_rel']*100:.3f} %, sinkage {e['sinkage_rel']*100:.3f} %, "
                   f"theta {e['theta_rel']*100:.3f} %, L_z {e['Lz_rel']*100:.3f} %, p_x {e['px_rel']*100:.3f} %, "
                   f"contact force {e['contact_force_rel']*100:.3f} % ({summary['macro_steps']} macro steps of "
                   f"{summary['macro_step_s']*1e3:.3f} ms on average, {summary['rejected_steps']} rejected)")
        paths["overlay"] = summary["overlay_png"]
    for kind, path in paths.items():
        _say(args, f"{kind}: {path}")
    _write_json(summary, args.json)
    return 0


def cmd_demo(args) -> int:
    from .report import run_demo

    log = (lambda *a, **k: None) if args.json == "-" else print
    result = run_demo(Path(args.out), lambda total, label: _Progress(args, total, label), log=log)
    s = result["case2"]
    err = s["vs_reference"]
    _say(args, f"\nCase 2 co-simulation ({s['algorithm']}, macro step {s['macro_step_s']*1e3:.3f} ms): "
               f"{s['duration_s']:g} s simulated in {s['wall_s']:.2f} s wall\n"
               f"against the reference: x {err['x_rel']*100:.3f} %, sinkage {err['sinkage_rel']*100:.3f} %, "
               f"L_z {err['Lz_rel']*100:.3f} %, contact force {err['contact_force_rel']*100:.3f} %\n"
               f"report: {result['report']}")
    _write_json(result, args.json)
    return 0


def _numbers(text: str | None) -> tuple[float, ...] | None:
    return tuple(float(v) for v in text.split(",") if v.strip()) if text else None


def cmd_convergence(args) -> int:
    """Exit 0 when every algorithm has an observed order; 1 when one has fewer than two stable runs to fit. A
    run that fails or goes unstable is a data point of the study (marked in the table), not a failure of it."""
    from .cache import cache_dir
    from .convergence import ALGORITHM_NAMES, convergence_study, markdown_table, missing_orders, write_report
    from .output import write_json

    algorithms = tuple(a.strip() for a in args.algorithms.split(",") if a.strip()) if args.algorithms \
        else ALGORITHM_NAMES
    quiet = args.quiet or args.json == "-"
    study = convergence_study(RollConfig(stop_time=args.stop_time or CONVERGENCE_STOP_TIME), algorithms,
                              _numbers(args.steps) or CONVERGENCE_STEPS, _numbers(args.tolerances), cache_dir(),
                              log=None if quiet else print)
    paths = write_report(study, args.out)
    _say(args, markdown_table(study))
    _say(args, f"figure: {paths['png']}\ntable: {paths['md']}")
    write_json(study, args.json)
    missing = missing_orders(study)
    if missing:
        print(f"softroll convergence: no observed order for {', '.join(missing)} (fewer than two stable runs)",
              file=sys.stderr)
    return 1 if missing else 0


def cmd_build(args) -> int:
    from .build import build_all

    paths = build_all(Path(args.out) if args.out else None, force=args.force,
                      log=(lambda *a, **k: None) if args.json == "-" else print)
    _write_json({"files": [str(p) for p in paths]}, args.json)
    return 0


def _add_physics_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--radius", type=float, default=DISC_RADIUS, help=f"disc radius R [m] (default {DISC_RADIUS:g})")
    p.add_argument("--width", type=float, default=None, help="out-of-plane width b [m] (default: Table I fit)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override any layer or contact parameter, e.g. --set nx=100 --set mu_static=0.5")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE ('-' for stdout only)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="softroll", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("table1", help="Case 1 statics: Table I and Fig. 5")
    _add_physics_options(p)
    p.add_argument("--out", default="out", help="folder for the figure (default out/)")
    p.set_defaults(func=cmd_table1)

    p = sub.add_parser("calibrate", help="fit the out-of-plane width b to Table I for a disc radius")
    _add_physics_options(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("settle", help="Case 1 dynamics: the disc released on the layer settles (monolithic)")
    _add_physics_options(p)
    p.add_argument("--weight", type=float, default=_SETTLE.weight, help=f"disc weight W [N] (default {_SETTLE.weight:g})")
    p.add_argument("--x", type=float, default=None, help="position on the layer [m] (default: the centre)")
    p.add_argument("--duration", type=float, default=_SETTLE.duration,
                   help=f"simulated time [s] (default {_SETTLE.duration:g})")
    p.add_argument("--step", type=float, default=_SETTLE.step, help=f"time step [s] (default {_SETTLE.step:g})")
    p.add_argument("--out", default="out", help="folder for the plot (default out/)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_settle)

    p = sub.add_parser("roll", help="Case 2: the disc rolls along the trajectory (reference or co-simulation)")
    _add_physics_options(p)
    p.add_argument("--engine", choices=("reference", "cosim"), default="cosim",
                   help="monolithic reference or FMU co-simulation (default cosim)")
    p.add_argument("--algorithm", default=DEFAULT_ALGORITHM, choices=tuple(ALGORITHMS),
                   help=f"co-simulation algorithm (default {DEFAULT_ALGORITHM})")
    steps = ", ".join(f"{name} {step:g}" for name, step in COSIM_STEP.items())
    p.add_argument("--step", type=float, default=None,
                   help=f"reference time step / co-simulation macro step [s] (default {_ROLL.step:g} / per "
                        f"algorithm: {steps}; energy's is its nominal step, its steps reach {ENERGY_MAX_STEPS} times it)")
    p.add_argument("--tolerance", type=float, default=None,
                   help=f"energy: absolute [J] and relative energy-residual tolerance (default {_ENERGY_TOL}); "
                        f"iterative: relative convergence tolerance (default {ITERATIVE_TOLERANCE:g})")
    for option, name, unit, text in (("--mass", "mass", "kg", "disc mass"), ("--x0", "x0", "m", "start position"),
                                     ("--travel", "travel", "m", "travel X_T"),
                                     ("--move-time", "duration", "s", "trajectory duration T"),
                                     ("--t-start", "t_start", "s", "trajectory start t0"),
                                     ("--stop-time", "stop_time", "s", "simulated time"),
                                     ("--kp", "kp", "N/m", "K39 = Kp"), ("--kd", "kd", "N s/m", "R40 = Kd")):
        default = _ROLL.disc.mass if name == "mass" else getattr(_ROLL, name)
        p.add_argument(option, type=float, default=default, help=f"{text} [{unit}] (default {default:g})")
    p.add_argument("--out", default="out", help="folder for CSV, figures and GIF (default out/)")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_roll)

    p = sub.add_parser("convergence", help="error against the reference as the macro step halves, per algorithm")
    p.add_argument("--algorithms", default=None,
                   help=f"comma-separated (default: {','.join(ALGORITHMS)}; about 4 min in all)")
    p.add_argument("--steps", default=None, help="comma-separated macro steps [s] (default "
                   f"{','.join(f'{h:g}' for h in CONVERGENCE_STEPS)})")
    p.add_argument("--tolerances", default=None,
                   help=f"comma-separated energy tolerances (abs [J] and rel), one per step (default {_ENERGY_TOL})")
    p.add_argument("--stop-time", type=float, default=None, help=f"simulated time [s] (default {CONVERGENCE_STOP_TIME:g})")
    p.add_argument("--out", default="out/convergence", help="folder for the plot, table and JSON")
    p.add_argument("--json", metavar="FILE", help="write the study as JSON to FILE ('-' for stdout only)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_convergence)

    p = sub.add_parser("demo", help="the main job: build if stale, Table I, Case 2 co-simulation vs reference")
    p.add_argument("--out", default="report", help="report folder (default report/)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON to FILE ('-' for stdout only)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("build", help="build SoftLayer.fmu, Disc.fmu, Controller.fmu and the system files")
    p.add_argument("--out", default=None, help="output folder (default dist/fmu)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--json", metavar="FILE", help="write the list of files as JSON")
    p.set_defaults(func=cmd_build)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"softroll {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ConvergenceError as exc:
        print(f"softroll {args.command}: solver failed: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:          # e.g. piped into `head`: stop quietly
        sys.stdout = open(os.devnull, "w")
        return 0


if __name__ == "__main__":
    sys.exit(main())
