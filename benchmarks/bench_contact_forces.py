"""Benchmark: convergence of the contact forces of Case 2, the reference's own and the co-simulation's.

Prints four tables, each with the measures of :func:`softroll.compare.compare` for the contact forces
(``contact_wrench_rel``: max over the run of max(|dF_x|, |dF_y|, |d tau| / R) over m g; ``normal_force_rel``
and ``tangential_force_rel``: max over the Fig. 7 times of the largest nodal difference over the largest nodal
normal force) and the motion (``x_rel``, ``sinkage_rel``):

(1) the monolithic reference against itself under step halving (1.25, 0.625, 0.3125 ms by default): each
    step against the finest, the successive differences and the order they give, p = log2(d_h / d_h/2); the
    nodal errors time by time (which node, which time); and where the wrench's largest error sits;
(2) the Gauss-Seidel co-simulation of the FMUs (``run_cosim``) at 4, 2, 1, 0.5, 0.25 ms against the reference
    at its default step and against the finest, with the observed order of each measure (least squares in
    log-log, :func:`softroll.convergence.observed_order`);
(3) the coupling error behind the tangential forces at rest: an in-process replica of the same Gauss-Seidel
    sweep (layer, disc, controller; ``softlayer.dynamics.LayerStepper``, ``disc.step``, the controller: the
    FMUs' code), first as the FMU steps the layer (checked against the FMU run to round-off), then with the
    layer's slip bookkeeping made continuous across macro steps (:class:`ContinuousSlipStepper`: the first
    substep of a step starts at the pose where the layer's last step ended, so that the tangential spring
    increments add up to the disc's motion), and, at the default step, with the layer given the disc's true
    motion over the step (end pose and twist by fixed-point iteration: the held twist removed);
(4) the tangential and normal nodal forces at rest (t = 1.9538 s) of each, against the reference's own
    accuracy there.

Run from the repository root: ``python benchmarks/bench_contact_forces.py`` (about 5 minutes on 2 cores;
``--quick`` runs 1.25 and 0.625 ms only). ``--json FILE`` writes every number.
"""
from __future__ import annotations

import argparse
import json
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from disc import DiscState, momenta
from disc import step as disc_step
from softlayer.contact import node_gains
from softlayer.dynamics import LayerStepper
from softlayer.interface import DiscUnknowns
from softroll.build import ensure_fmus
from softroll.compare import compare, nodal_force_errors
from softroll.convergence import observed_order
from softroll.fmus import equilibrium
from softroll.results import RollResult, Snapshot
from softroll.run_cosim import run_cosim
from softroll.run_reference import run_reference, sinkage
from softroll.scenarios import RollConfig

REF_STEPS = (1.25e-3, 6.25e-4, 3.125e-4)
COSIM_STEPS = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)
MEASURES = ("contact_wrench_rel", "normal_force_rel", "tangential_force_rel", "x_rel", "sinkage_rel")
SHORT = {"contact_wrench_rel": "wrench", "normal_force_rel": "Fn", "tangential_force_rel": "Ft", "x_rel": "x",
         "sinkage_rel": "sinkage"}
REST_TIME = 1.9538


# ------------------------------------------------------------------------------ the in-process replica
class SlipCarryStepper(LayerStepper):
    """The proposed fix of ``LayerStepper.step``: the tangential spring increments count the whole motion of
    the disc.

    The layer extrapolates the disc over a step with its twist held, pose + twist t, and ends the step at
    ``end_pose`` = pose + twist dt; the disc really ends at pose + twist dt + a dt^2 / 2. The next step starts
    from the disc's true pose, so the layer's contact geometry follows the disc, but the spring increments
    (``softlayer.contact``: Delta w from ``pose_prev``) never count the difference, pose - end_pose: every
    macro step drops a slip of order a dt^2 at each contact node, and the sticking nodes' springs drift. Here
    that difference is added to the increments (``pending``), spread over the substeps of the following
    steps at the rate it arose (a fraction min(1, dt / dt_last) per step: a short step that lands on a
    snapshot time after a long one takes its share only, not the long step's whole difference). The
    geometry is unchanged."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.end_pose, self.pending, self.last_dt = None, np.zeros(3), None

    def reset(self):
        super().reset()
        self.end_pose, self.pending, self.last_dt = None, np.zeros(3), None

    def set_equilibrium(self, x, weight):
        pose = super().set_equilibrium(x, weight)
        self.end_pose, self.pending, self.last_dt = pose.copy(), np.zeros(3), None
        return pose

    def step(self, dt, pose, twist):
        pose, twist = np.asarray(pose, float), np.asarray(twist, float)
        n_sub = self.substeps(dt)
        h = dt / n_sub
        if self.end_pose is not None:
            self.pending = self.pending + (self.end_pose - pose)     # the motion the last step did not count
        share = self.pending * (1.0 if self.last_dt is None else min(1.0, dt / self.last_dt))
        for k in range(n_sub):
            start = pose + twist * (k * h)
            end = pose + twist * ((k + 1) * h)
            sol = self.integrator.advance(h, DiscUnknowns.given(end, twist), start + share / n_sub)
        self.pending = self.pending - share
        self.end_pose, self.last_dt = end, dt
        self.wrench = sol.contact.wrench.copy()
        return self.wrench.copy()

    def get_state(self):
        return {**super().get_state(), "end_pose": None if self.end_pose is None else self.end_pose.copy(),
                "pending": self.pending.copy(), "last_dt": self.last_dt}

    def set_state(self, state):
        super().set_state(state)
        self.end_pose = None if state["end_pose"] is None else np.array(state["end_pose"], float)
        self.pending, self.last_dt = np.array(state["pending"], float), state["last_dt"]


class LumpedSlipStepper(SlipCarryStepper):
    """A simpler variant (diagnostic): the first substep of a step starts at the last ``end_pose``, so that the
    whole difference goes into one substep, however short."""

    def step(self, dt, pose, twist):
        pose, twist = np.asarray(pose, float), np.asarray(twist, float)
        n_sub = self.substeps(dt)
        h = dt / n_sub
        for k in range(n_sub):
            start = self.end_pose if k == 0 and self.end_pose is not None else pose + twist * (k * h)
            end = pose + twist * ((k + 1) * h)
            sol = self.integrator.advance(h, DiscUnknowns.given(end, twist), start)
        self.end_pose = end
        self.wrench = sol.contact.wrench.copy()
        return self.wrench.copy()


class TrueMotionStepper(SlipCarryStepper):
    """The layer given the disc's motion over the step, constant acceleration from (pose, twist) to
    (end_pose, end_twist): no held twist, no extrapolated end pose (a diagnostic: it needs the disc's step
    end, hence a fixed point)."""

    def step(self, dt, pose, twist, end_pose=None, end_twist=None):
        pose, twist = np.asarray(pose, float), np.asarray(twist, float)
        n_sub = self.substeps(dt)
        h = dt / n_sub
        acc = (np.asarray(end_twist) - twist) / dt
        for k in range(n_sub):
            t0, t1 = k * h, (k + 1) * h
            start = pose + twist * t0 + 0.5 * acc * t0**2
            end = pose + twist * t1 + 0.5 * acc * t1**2
            sol = self.integrator.advance(h, DiscUnknowns.given(end, twist + acc * t1), start)
        self.end_pose = end
        self.wrench = sol.contact.wrench.copy()
        return self.wrench.copy()


class ProbeStepper(LayerStepper):
    """The FMU's stepper, unchanged, measuring what each step leaves uncounted: at the start of a step, the
    tangential spring force k_t |t . dw| that the disc's motion the last step did not see (pose - its end
    pose, at the disc point of each contact node) would have added; the largest and the mean over the
    contact nodes and steps [N]."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.end_pose, self.t = None, 0.0
        self.probe = {"largest_N": 0.0, "at_s": None, "mean_N": 0.0, "steps": 0}

    def step(self, dt, pose, twist):
        pose = np.asarray(pose, float)
        integ = self.integrator
        active = integ.state.active
        if self.end_pose is not None and active.any():
            gap = pose - self.end_pose
            r = self.model.top_positions[active] + integ.top_displacement[active] - pose[:2]
            n = r / np.linalg.norm(r, axis=1)[:, None]
            dw = gap[:2] + gap[2] * np.column_stack([-r[:, 1], r[:, 0]])
            force = np.abs(node_gains(integ.contact, self.model.top_area[active]).k_tangential
                           * (n[:, 0] * dw[:, 1] - n[:, 1] * dw[:, 0]))
            p = self.probe
            if force.max() > p["largest_N"]:
                p["largest_N"], p["at_s"] = float(force.max()), self.t
            p["mean_N"] = (p["mean_N"] * p["steps"] + float(force.mean())) / (p["steps"] + 1)
            p["steps"] += 1
        wrench = super().step(dt, pose, twist)
        self.end_pose, self.t = pose + np.asarray(twist, float) * dt, self.t + dt
        return wrench


def _grid(stop: float, step: float, landings) -> np.ndarray:
    """The master's communication points [s]: multiples of ``step``, a step split at each landing time."""
    step_ns, stop_ns = int(round(step * 1e9)), int(round(stop * 1e9))
    marks = sorted({int(round(t * 1e9)) for t in landings if 0 < t < stop})
    t, out = 0, [0]
    while t < stop_ns:
        nxt = min((t // step_ns + 1) * step_ns, stop_ns)
        nxt = next((m for m in marks if t < m < nxt), nxt)
        out.append(nxt)
        t = nxt
    return np.array(out) * 1e-9


def replica(config: RollConfig, step: float, stepper=LayerStepper) -> RollResult:
    """Gauss-Seidel (layer, disc, controller) at macro step ``step`` [s] in process, as ``run_cosim`` runs
    the FMUs: the layer steps from the disc's pose and twist at the step start, the disc with the layer's
    end-of-step wrench and the controller's force from the step start. Returns a RollResult (the columns
    that :func:`compare` reads, the Fig. 7 snapshots)."""
    layer = stepper(config.layer, config.contact, config.disc.radius, config.step)
    layer.set_equilibrium(config.x0, config.disc.weight)
    pose, wrench = equilibrium(config)
    state = DiscState(np.array(pose), np.zeros(3))
    law = config.controller()
    times = _grid(config.stop_time, step, tuple(config.snapshot_times) + config.frame_times)
    force = law(0.0, state.pose[0], 0.0).force
    rows, surfaces = [], []

    def record(w):
        rows.append((*state.pose, *momenta(config.disc, state.twist), *w))
        surfaces.append((layer.top_normal_force, layer.top_tangential_force))

    record(np.array(wrench))
    start = time.perf_counter()
    for t0, t1 in zip(times[:-1], times[1:]):
        h = t1 - t0
        if isinstance(layer, TrueMotionStepper):
            saved, guess = layer.get_state(), disc_step(config.disc, state, rows[-1][6:9], force, h)
            for _ in range(50):
                layer.set_state(saved)
                w = layer.step(h, state.pose, state.twist, guess.pose, guess.twist)
                new = disc_step(config.disc, state, w, force, h)
                done = np.max(np.abs(new.pose - guess.pose)) < 1e-15
                guess = new
                if done:
                    break
            state = new
        else:
            w = layer.step(h, state.pose, state.twist)
            state = disc_step(config.disc, state, w, force, h)
        force = law(t1, state.pose[0], state.twist[0]).force
        record(w)
    wall = time.perf_counter() - start
    a = np.array(rows)
    series = {"t": times, "x": a[:, 0], "y": a[:, 1], "theta": a[:, 2], "p_x": a[:, 3], "L_z": a[:, 5],
              "F_x": a[:, 6], "F_y": a[:, 7], "tau": a[:, 8]}
    series["sinkage"] = sinkage(config, series["y"])
    index = {int(round(t * 1e9)): k for k, t in enumerate(times)}
    none = np.zeros(config.layer.nx + 1)
    snaps = [Snapshot(t, none, none, none, *surfaces[index[int(round(t * 1e9))]], a[index[int(round(t * 1e9))], :3])
             for t in config.snapshot_times]
    result = RollResult(config, series, snaps, [], None, wall, len(times) - 1, engine="replica",
                        algorithm=f"gauss-seidel ({stepper.__name__})")
    result.probe = getattr(layer, "probe", None)
    return result


# ------------------------------------------------------------------------------ helpers
def _pct(v) -> str:
    return "    n/a" if v is None or not math.isfinite(v) else f"{v * 100:7.3f}"


def _order(d_coarse, d_fine) -> float:
    return math.log2(d_coarse / d_fine) if d_coarse and d_fine and d_coarse > 0 and d_fine > 0 else float("nan")


def wrench_peak(a: RollResult, b: RollResult) -> tuple[str, float, float]:
    """(component, time [s], error [N]) of the largest wrench error of ``a`` against ``b``."""
    t = a.series["t"]
    best = ("", 0.0, -1.0)
    for name, scale in (("F_x", 1.0), ("F_y", 1.0), ("tau", a.config.disc.radius)):
        d = np.abs(a.series[name] - np.interp(t, b.series["t"], b.series[name])) / scale
        k = int(np.argmax(d))
        if d[k] > best[2]:
            best = (name if name != "tau" else "tau/R", float(t[k]), float(d[k]))
    return best


def at_rest(a: RollResult, b: RollResult) -> dict:
    """The nodal errors [N] of ``a`` against ``b`` at REST_TIME."""
    row = next(r for r in nodal_force_errors(a, b) if abs(r["t"] - REST_TIME) < 1e-9)
    return row


def _runs(cache: Path | None, key: str, make):
    """``make()``, or its pickle in ``cache`` (to rerun the printing without the runs)."""
    if cache is None:
        return make()
    path = cache / f"{key}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    value = make()
    cache.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(value))
    return value


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stop-time", type=float, default=2.0, help="simulated time [s] (default 2)")
    parser.add_argument("--quick", action="store_true", help="reference 1.25, 0.625 ms; co-simulation 2, 1 ms")
    parser.add_argument("--no-true-motion", action="store_true", help="skip the true-motion diagnostic (slow)")
    parser.add_argument("--cache", type=Path, help="keep the runs here as pickles (rerun the tables for free)")
    parser.add_argument("--json", type=Path, help="write every number to this JSON file")
    args = parser.parse_args(argv)
    ref_steps = REF_STEPS[:2] if args.quick else REF_STEPS
    cosim_steps = (2e-3, 1e-3) if args.quick else COSIM_STEPS
    base = RollConfig(stop_time=args.stop_time)
    fmu_dir = ensure_fmus()
    out: dict = {"stop_time_s": base.stop_time, "reference_steps_s": ref_steps, "cosim_steps_s": cosim_steps}
    started = time.perf_counter()

    # (1) the reference against itself --------------------------------------------------------------
    refs = {h: _runs(args.cache, f"ref_{h:g}_{base.stop_time:g}", lambda h=h: run_reference(RollConfig(
        stop_time=base.stop_time, step=h))) for h in ref_steps}
    finest = refs[ref_steps[-1]]
    default_ref = refs[base.step]
    print(f"(1) the monolithic reference under step halving, {base.stop_time:g} s of Case 2 "
          f"(wall: " + ", ".join(f"{h * 1e3:g} ms {r.wall_s:.1f} s" for h, r in refs.items()) + ")")
    print("    " + " ".join(f"{SHORT[k]:>9s}" for k in MEASURES) + "   [%]")
    self_rows = []
    for h in ref_steps[:-1]:
        e = compare(refs[h], finest, absolute=True)
        self_rows.append({"step_s": h, "against_s": ref_steps[-1], **e})
        print(f"    {h * 1e3:6.4g} ms vs {ref_steps[-1] * 1e3:g} ms: " + " ".join(f"{_pct(e[k]):>9s}" for k in MEASURES))
    successive = []
    for h, h2 in zip(ref_steps[:-1], ref_steps[1:]):
        e = compare(refs[h], refs[h2], absolute=True)
        successive.append({"step_s": h, "against_s": h2, **e})
        print(f"    {h * 1e3:6.4g} ms vs {h2 * 1e3:g} ms: " + " ".join(f"{_pct(e[k]):>9s}" for k in MEASURES))
    orders = {k: _order(successive[0][k], successive[1][k]) for k in MEASURES} if len(successive) > 1 else {}
    if orders:
        print("    order log2(d_h / d_h/2):  " + " ".join(f"{orders[k]:9.2f}" for k in MEASURES))
    peak = wrench_peak(default_ref, finest)
    print(f"    the wrench's largest error at {base.step * 1e3:g} ms: {peak[0]} at t = {peak[1]:.5f} s, {peak[2]:.3f} N")
    print("    nodal errors time by time, normal / tangential [% of max Fn_ref] (node):")
    for h in ref_steps[:-1]:
        rows = nodal_force_errors(refs[h], finest)
        print(f"    {h * 1e3:6.4g} ms: " + "  ".join(
            f"{r['t']:g}: {r['normal_rel'] * 100:.2f} ({r['normal_node']}) / {r['tangential_rel'] * 100:.2f}"
            for r in rows if r["t"] > 0))
    out["reference"] = {"against_finest": self_rows, "successive": successive, "order": orders,
                        "wrench_peak": peak,
                        "nodal": {h: nodal_force_errors(refs[h], finest) for h in ref_steps[:-1]}}

    # (2) the co-simulation of the FMUs ----------------------------------------------------------------
    print(f"\n(2) Gauss-Seidel co-simulation of the FMUs ({fmu_dir}) against the reference")
    fmu_runs = {h: _runs(args.cache, f"gs_{h:g}_{base.stop_time:g}", lambda h=h: run_cosim(base, "gauss-seidel", h))
                for h in cosim_steps}
    out["cosim"] = _table(fmu_runs, {f"{base.step * 1e3:g} ms": default_ref,
                                     f"{ref_steps[-1] * 1e3:g} ms": finest})

    # (3) the coupling error: the replica, then the fix ------------------------------------------------
    print("\n(3) the in-process replica of the sweep (the FMUs' code) and the continuous slip bookkeeping")
    plain = {h: _runs(args.cache, f"replica_{h:g}_{base.stop_time:g}", lambda h=h: replica(base, h))
             for h in cosim_steps}
    same = max(max(float(np.max(np.abs(plain[h].series[c] - fmu_runs[h].series[c]))) for c in ("F_x", "F_y", "tau"))
               for h in cosim_steps)
    same_nodes = max(max(float(np.max(np.abs(a.Ft - b.Ft))) for a, b in zip(plain[h].snapshots, fmu_runs[h].snapshots))
                     for h in cosim_steps)
    print(f"    replica against the FMU runs: wrench within {same:.1e} N, nodal Ft within {same_nodes:.1e} N")
    fixed = {h: _runs(args.cache, f"fixed_{h:g}_{base.stop_time:g}", lambda h=h: replica(base, h, ContinuousSlipStepper))
             for h in cosim_steps}
    print("    with ContinuousSlipStepper (the fix):")
    out["fixed"] = _table(fixed, {f"{base.step * 1e3:g} ms": default_ref, f"{ref_steps[-1] * 1e3:g} ms": finest})
    out["replica_vs_fmu_N"] = {"wrench": same, "Ft": same_nodes}

    # (4) at rest ---------------------------------------------------------------------------------------
    print(f"\n(4) the nodal forces at rest, t = {REST_TIME} s, against the reference at {ref_steps[-1] * 1e3:g} ms "
          "[N] (node)")
    rest = {}
    cases = [(f"reference {h * 1e3:g} ms", refs[h]) for h in ref_steps[:-1]]
    cases += [(f"FMUs, Gauss-Seidel {h * 1e3:g} ms", fmu_runs[h]) for h in cosim_steps]
    cases += [(f"fixed, Gauss-Seidel {h * 1e3:g} ms", fixed[h]) for h in cosim_steps]
    if not args.no_true_motion:
        true_motion = _runs(args.cache, f"true_{base.step:g}_{base.stop_time:g}",
                            lambda: replica(base, base.step, TrueMotionStepper))
        cases.append((f"true motion, Gauss-Seidel {base.step * 1e3:g} ms", true_motion))
    for name, run in cases:
        r = at_rest(run, finest)
        rest[name] = r
        print(f"    {name:38s} |dFt| {r['tangential_abs']:.4f} ({r['tangential_node']:3d})   |dFn| "
              f"{r['normal_abs']:.4f} ({r['normal_node']:3d})")
    out["at_rest"] = rest
    out["wall_s"] = time.perf_counter() - started
    print(f"\nwall {out['wall_s']:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=_plain) + "\n")
    return out


def _plain(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return repr(value)


def _table(runs: dict, references: dict) -> dict:
    """Print each run's measures against each reference, and the observed orders."""
    table = {}
    for label, ref in references.items():
        print(f"    against the reference at {label}:  " + " ".join(f"{SHORT[k]:>9s}" for k in MEASURES) + "   [%]"
              "   wrench peak")
        rows = []
        for h, run in runs.items():
            e = compare(run, ref, absolute=True)
            peak = wrench_peak(run, ref)
            rows.append({"step_s": h, **e, "wrench_peak": peak, "wall_s": run.wall_s})
            print(f"      {h * 1e3:6.4g} ms {' ' * 20}" + " ".join(f"{_pct(e[k]):>9s}" for k in MEASURES)
                  + f"   {peak[0]} t = {peak[1]:.4f} s")
        order = {k: observed_order([r["step_s"] for r in rows], [np.nan if r[k] is None else r[k] for r in rows])
                 for k in MEASURES}
        print(f"      observed order {' ' * 17}" + " ".join(f"{order[k]:9.2f}" for k in MEASURES))
        table[label] = {"runs": rows, "order": order}
    return table


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
