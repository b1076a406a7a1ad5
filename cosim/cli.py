"""The ``softroll`` command line: one subcommand per job, each calling one library function.

Exit codes: 0 success, 1 a check failed or a solver did not converge, 2 bad usage or invalid parameters.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

from softlayer import ContactParameters, LayerParameters
from softlayer.interface import ConvergenceError

__all__ = ["main"]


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
    if target is None:
        return
    text = json.dumps(data, indent=2)
    if target == "-":
        print(text)
    else:
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        Path(target).write_text(text + "\n")


def _say(args, text: str) -> None:
    """Human-readable output, silenced when the JSON goes to stdout."""
    if getattr(args, "json", None) != "-":
        print(text)


def cmd_table1(args) -> int:
    from .figures import plot_fig5
    from .table1 import format_table1, run_table1

    layer, contact = _parameters(args)
    start = time.perf_counter()
    result = run_table1(layer, contact, args.radius)
    result["wall_s"] = time.perf_counter() - start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_fig5(result, out / "fig5_force_deformation.png")
    _say(args, format_table1(result))
    _say(args, f"penetration of the penalty springs at {result['rows'][-1]['force_N']:.1f} N: "
               f"{result['penetration_mm']*1e3:.2f} um; wall time {result['wall_s']:.2f} s\nFig. 5: {fig}")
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


def _add_physics_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--radius", type=float, default=0.05, help="disc radius R [m] (default 0.05)")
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


if __name__ == "__main__":
    sys.exit(main())
