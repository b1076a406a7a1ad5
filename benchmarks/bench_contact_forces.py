"""Benchmark: convergence of the contact forces of Case 2, the reference's own and the co-simulation's.

The measures are those of :func:`softroll.compare.compare` for the contact forces: ``contact_wrench_rel``
(max over the run of max(|dF_x|, |dF_y|, |d tau| / R) over m g), ``contact_wrench_mean_rel`` (its time mean),
``normal_force_rel`` and ``tangential_force_rel`` (max over the Fig. 7 times of the largest nodal difference
over the largest nodal normal force), with ``x_rel`` and ``sinkage_rel`` beside them. Tables:

(1) the monolithic reference against itself under step halving (1.25, 0.625, 0.3125 ms; ``--extra-fine``
    adds 0.15625 ms): each step against the finest, the successive differences and the order they give,
    p = log2(d_h / d_h/2), where the wrench's largest error sits, and the nodal errors time by time;
(2) the Gauss-Seidel co-simulation of the FMUs (``run_cosim``) at 4, 2, 1.25 (the default), 1, 0.5 and 0.25 ms
    against the reference at its default step and against the finest, with the observed order of each
    measure (least squares in log-log, :func:`softroll.convergence.observed_order`);
(3) the coupling error behind the tangential forces: an in-process replica of the same sweep (layer, disc,
    controller: ``softlayer.dynamics.LayerStepper``, ``disc.step`` and the controller, the FMUs' code),
    checked against the FMU runs to round-off, measuring the tangential spring force that each macro step
    leaves uncounted (:class:`ProbeStepper`); then the same sweep with the fix, :class:`SlipCarryStepper`;
(4) the nodal forces at rest (t = 1.9538 s) of each against the finest reference, beside the reference's own
    accuracy there, and two diagnostics at 4 ms and the default step: the whole uncounted motion put into
    the first substep (:class:`LumpedSlipStepper`) and the layer given the disc's true motion over the step
    (:class:`TrueMotionStepper`, no held twist: a fixed point on the disc's step end);
(5) why the largest wrench error does not converge: one node entering contact (node 88 at t = 0.4063 s) in
    the reference at 1.25 ms down to 0.039 ms over 0.42 s: its force reaches about 0.6 N within two steps
    even at 0.039 ms and F_y jumps by about 1 % of m g ("--no-entry" skips it).

Run from the repository root: ``python benchmarks/bench_contact_forces.py`` (about 4 minutes on 2 cores;
``--quick``: reference 1.25 and 0.625 ms, co-simulation 2 and 1 ms). ``--json FILE`` writes every number;
``--figures DIR`` the nodal forces at 1.25 ms and the node entry; ``--cache DIR`` keeps the runs (delete it
when ``softlayer`` changes).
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

from softroll.disc import DiscState, momenta
from softroll.disc import step as disc_step
from softroll.softlayer.contact import node_gains
from softroll.softlayer.dynamics import LayerStepper
from softroll.softlayer.interface import DiscUnknowns
from softroll.build import ensure_fmus
from softroll.compare import compare, nodal_force_errors
from softroll.convergence import observed_order
from softroll.fmus import equilibrium
from softroll.results import RollResult, Snapshot
from softroll.run_cosim import run_cosim
from softroll.run_reference import run_reference, sinkage
from softroll.scenarios import RollConfig

REF_STEPS = (1.25e-3, 6.25e-4, 3.125e-4)
COSIM_STEPS = (4e-3, 2e-3, 1.25e-3, 1e-3, 5e-4, 2.5e-4)
MEASURES = ("contact_wrench_rel", "contact_wrench_mean_rel", "normal_force_rel", "tangential_force_rel", "x_rel",
            "sinkage_rel")
SHORT = {"contact_wrench_rel": "wrench", "contact_wrench_mean_rel": "mean", "normal_force_rel": "Fn",
         "tangential_force_rel": "Ft", "x_rel": "x", "sinkage_rel": "sinkage"}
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
    parser.add_argument("--extra-fine", action="store_true", help="add a reference at 0.15625 ms (+ 20 s)")
    parser.add_argument("--no-entry", action="store_true", help="skip (5), the node entry at fine steps (40 s)")
    parser.add_argument("--figures", type=Path, help="write the figures into this folder")
    parser.add_argument("--cache", type=Path, help="keep the runs here as pickles (rerun the tables for free)")
    parser.add_argument("--json", type=Path, help="write every number to this JSON file")
    args = parser.parse_args(argv)
    ref_steps = REF_STEPS[:2] if args.quick else REF_STEPS + ((REF_STEPS[-1] / 2,) if args.extra_fine else ())
    cosim_steps = (2e-3, 1e-3) if args.quick else COSIM_STEPS
    base = RollConfig(stop_time=args.stop_time)
    fmu_dir = ensure_fmus()
    out: dict = {"stop_time_s": base.stop_time, "reference_steps_s": ref_steps, "cosim_steps_s": cosim_steps}
    started = time.perf_counter()
    tag = f"{base.stop_time:g}"

    # (1) the reference against itself --------------------------------------------------------------
    refs = {h: _runs(args.cache, f"ref_{h:g}_{tag}", lambda h=h: run_reference(RollConfig(
        stop_time=base.stop_time, step=h))) for h in ref_steps}
    finest, default_ref = refs[ref_steps[-1]], refs[base.step]
    print(f"(1) the monolithic reference under step halving, {base.stop_time:g} s of Case 2 (wall: "
          + ", ".join(f"{h * 1e3:g} ms {r.wall_s:.1f} s" for h, r in refs.items()) + ")")
    print(" " * 27 + " ".join(f"{SHORT[k]:>8s}" for k in MEASURES) + "   [%]   largest wrench error")
    self_rows, successive = [], []
    for rows, pairs in ((self_rows, [(h, ref_steps[-1]) for h in ref_steps[:-1]]),
                        (successive, list(zip(ref_steps[:-1], ref_steps[1:])))):
        for h, h2 in pairs:
            e = compare(refs[h], refs[h2], absolute=True)
            peak = wrench_peak(refs[h], refs[h2])
            rows.append({"step_s": h, "against_s": h2, **e, "wrench_peak": peak})
            if rows is successive and h2 == ref_steps[-1]:
                continue                                      # printed with the rows against the finest
            print(f"    {h * 1e3:7.5g} ms vs {h2 * 1e3:<7.5g} ms " + " ".join(f"{_pct(e[k]):>8s}" for k in MEASURES)
                  + f"   {peak[0]} {peak[2]:.3f} N at t = {peak[1]:.4f} s")
    orders = {k: [_order(a[k], b[k]) for a, b in zip(successive[:-1], successive[1:])] for k in MEASURES}
    for j in range(len(successive) - 1):
        print(f"    order log2(d_h / d_h/2) at {ref_steps[j] * 1e3:g} ms " + " ".join(
            f"{orders[k][j]:8.2f}" for k in MEASURES))
    print("    nodal errors against the finest, time by time: t: normal (node) / tangential [% of max Fn_ref]")
    for h in ref_steps[:-1]:
        print(f"    {h * 1e3:7.5g} ms  " + "  ".join(
            f"{r['t']:g}: {r['normal_rel'] * 100:.2f} ({r['normal_node']}) / {r['tangential_rel'] * 100:.2f}"
            for r in nodal_force_errors(refs[h], finest) if r["t"] > 0))
    out["reference"] = {"against_finest": self_rows, "successive": successive, "order": orders,
                        "nodal": {f"{h:g}": nodal_force_errors(refs[h], finest) for h in ref_steps[:-1]}}
    references = {f"{base.step * 1e3:g} ms": default_ref, f"{ref_steps[-1] * 1e3:g} ms": finest}

    # (2) the co-simulation of the FMUs ----------------------------------------------------------------
    print(f"\n(2) Gauss-Seidel co-simulation of the FMUs ({fmu_dir}) against the reference")
    fmu_runs = {h: _runs(args.cache, f"gs_{h:g}_{tag}", lambda h=h: run_cosim(base, "gauss-seidel", h))
                for h in cosim_steps}
    out["cosim"] = _table(fmu_runs, references)
    _nodal_by_time(fmu_runs[base.step] if base.step in fmu_runs else None, finest, "FMUs")

    # (3) the coupling error: the replica, then the fix ------------------------------------------------
    print("\n(3) the in-process replica of the sweep (the FMUs' code)")
    plain = {h: _runs(args.cache, f"probe_{h:g}_{tag}", lambda h=h: replica(base, h, ProbeStepper))
             for h in cosim_steps}
    same = max(max(float(np.max(np.abs(plain[h].series[c] - fmu_runs[h].series[c]))) for c in ("F_x", "F_y", "tau"))
               for h in cosim_steps)
    same_nodes = max(max(float(np.max(np.abs(a.Ft - b.Ft))) for a, b in zip(plain[h].snapshots, fmu_runs[h].snapshots))
                     for h in cosim_steps)
    print(f"    replica against the FMU runs: wrench within {same:.1e} N, nodal Ft within {same_nodes:.1e} N")
    print("    tangential spring force left uncounted per macro step (k_t |t . (pose - end pose)| at the contact nodes):")
    for h, run in plain.items():
        p = run.probe
        print(f"      {h * 1e3:6.4g} ms: largest {p['largest_N']:.4f} N (t = {p['at_s']:.3f} s), mean {p['mean_N']:.5f} N")
    probe_order = observed_order(list(plain), [r.probe["largest_N"] for r in plain.values()])
    print(f"      observed order of the largest: {probe_order:.2f}")
    fixed = {h: _runs(args.cache, f"carry_{h:g}_{tag}", lambda h=h: replica(base, h, SlipCarryStepper))
             for h in cosim_steps}
    print("    with SlipCarryStepper (the fix):")
    out["fixed"] = _table(fixed, references)
    _nodal_by_time(fixed[base.step] if base.step in fixed else None, finest, "fixed")
    out["replica_vs_fmu_N"] = {"wrench": same, "Ft": same_nodes}
    out["uncounted"] = {f"{h:g}": run.probe for h, run in plain.items()}

    # (4) at rest ---------------------------------------------------------------------------------------
    print(f"\n(4) the nodal forces at rest, t = {REST_TIME} s, against the reference at {ref_steps[-1] * 1e3:g} ms "
          "[N] (node)")
    cases = [(f"reference {h * 1e3:g} ms", refs[h]) for h in ref_steps[:-1]]
    cases += [(f"FMUs, Gauss-Seidel {h * 1e3:g} ms", run) for h, run in fmu_runs.items()]
    cases += [(f"fixed, Gauss-Seidel {h * 1e3:g} ms", run) for h, run in fixed.items()]
    for h in sorted({max(cosim_steps), base.step}, reverse=True):
        for name, stepper in (("lumped", LumpedSlipStepper), ("true motion", TrueMotionStepper)):
            run = _runs(args.cache, f"{stepper.__name__}_{h:g}_{tag}", lambda h=h, s=stepper: replica(base, h, s))
            e = compare(run, finest)
            cases.append((f"{name}, Gauss-Seidel {h * 1e3:g} ms", run))
            print(f"    ({name} at {h * 1e3:g} ms against {ref_steps[-1] * 1e3:g} ms: " + ", ".join(
                f"{SHORT[k]} {_pct(e[k]).strip()} %" for k in MEASURES) + ")")
    rest = {}
    for name, run in cases:
        r = at_rest(run, finest)
        rest[name] = r
        print(f"    {name:38s} |dFt| {r['tangential_abs']:.4f} ({r['tangential_node']:3d})   |dFn| "
              f"{r['normal_abs']:.4f} ({r['normal_node']:3d})")
    out["at_rest"] = rest
    if not args.no_entry and not args.quick:
        out["entry"] = _entry(args.cache, args.figures)
    if args.figures:
        from softroll.figures import plot_nodal_forces

        args.figures.mkdir(parents=True, exist_ok=True)
        for name, run in (("fmus", fmu_runs.get(base.step)), ("fixed", fixed.get(base.step))):
            if run is not None:
                print("figure:", plot_nodal_forces(run, finest, args.figures / f"nodal_forces_{name}_1.25ms.png",
                                                   label=f"Gauss-Seidel 1.25 ms ({name})"))
    out["wall_s"] = time.perf_counter() - started
    print(f"\nwall {out['wall_s']:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=_plain) + "\n")
    return out


ENTRY_STEPS = (1.25e-3, 6.25e-4, 3.125e-4, 1.5625e-4, 7.8125e-5, 3.90625e-5)
ENTRY_NODE, ENTRY_STOP = 88, 0.42          # the front node that enters contact at t = 0.4063 s


def _entry(cache, figures) -> dict:
    """(5) One node entering contact, the reference at ENTRY_STEPS over 0.42 s: the node's force at its first
    two steps in contact, the jump of F_y there, and the largest F_y difference from the finest over 0.3-0.42 s."""
    from softroll.monolithic import MonolithicReference

    def run(h):
        config = RollConfig(step=h, stop_time=ENTRY_STOP)
        ref = MonolithicReference(config.layer, config.contact, config.disc, config.controller())
        ref.start_at_equilibrium(config.x0)
        t, fy, fn = [0.0], [ref.wrench[1]], [ref.layer.normal[ENTRY_NODE]]
        for _ in range(config.n_steps):
            ref.step(min(h, config.stop_time - ref.t))
            t.append(ref.t), fy.append(ref.wrench[1]), fn.append(ref.layer.normal[ENTRY_NODE])
        return np.array(t), np.array(fy), np.array(fn)

    runs = {h: _runs(cache, f"entry_{h:g}", lambda h=h: run(h)) for h in ENTRY_STEPS}
    t_f, fy_f, _ = runs[ENTRY_STEPS[-1]]
    print(f"\n(5) node {ENTRY_NODE} entering contact (t = 0.4063 s), the reference at fine steps [N]")
    rows = []
    for h, (t, fy, fn) in runs.items():
        k = int(np.argmax(fn > 0))
        window = t > 0.3
        diff = float(np.max(np.abs(fy - np.interp(t, t_f, fy_f))[window]))
        rows.append({"step_s": h, "entry_s": float(t[k]), "first_N": float(fn[k]), "second_N": float(fn[k + 1]),
                     "F_y_jump_N": float(fy[k] - fy[k - 1]), "max_dF_y_N": diff})
        print(f"    {h * 1e3:9.6g} ms: enters at t = {t[k]:.6f} s, node force {fn[k]:.3f} then {fn[k + 1]:.3f}; F_y "
              f"jumps {fy[k] - fy[k - 1]:+.3f} N ({(fy[k] - fy[k - 1]) / 49.05 * 100:+.2f} % of m g); largest "
              f"|F_y - F_y(finest)| over 0.3-0.42 s {diff:.3f} N")
    if figures:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figures.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.5), sharex=True)
        for h, (t, fy, fn) in runs.items():
            sel = (t > 0.4045) & (t < 0.4085)
            axes[0].plot(t[sel] * 1e3, fy[sel], ".-", ms=3, lw=0.8, label=f"{h * 1e3:g} ms")
            axes[1].plot(t[sel] * 1e3, fn[sel], ".-", ms=3, lw=0.8)
        axes[0].set_ylabel("F_y on the disc [N]")
        axes[1].set_ylabel(f"normal force of node {ENTRY_NODE} [N]")
        axes[1].set_xlabel("t [ms]")
        axes[0].legend(fontsize=7, title="reference step", title_fontsize=7)
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.suptitle("A node entering contact: F_y jumps within < 0.08 ms at every step", fontsize=9)
        fig.tight_layout()
        fig.savefig(figures / "node_entry_F_y.png", dpi=110)
        plt.close(fig)
        print("figure:", figures / "node_entry_F_y.png")
    return {"node": ENTRY_NODE, "runs": rows}


def _nodal_by_time(run, finest, label) -> None:
    if run is None:
        return
    print(f"    {label} at the default step against the finest, time by time: t: normal (node) / tangential [%]")
    print("      " + "  ".join(f"{r['t']:g}: {r['normal_rel'] * 100:.2f} ({r['normal_node']}) / "
                              f"{r['tangential_rel'] * 100:.2f} ({r['tangential_node']})"
                              for r in nodal_force_errors(run, finest) if r["t"] > 0))


def _plain(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return repr(value)


def _table(runs: dict, references: dict) -> dict:
    """Print each run's measures against each reference, and the observed order of each measure."""
    table = {}
    for label, ref in references.items():
        print(f"    against the reference at {label}:" + " " * (13 - len(label))
              + " ".join(f"{SHORT[k]:>8s}" for k in MEASURES) + "   [%]   largest wrench error")
        rows = []
        for h, run in runs.items():
            e = compare(run, ref, absolute=True)
            peak = wrench_peak(run, ref)
            rows.append({"step_s": h, **e, "wrench_peak": peak, "wall_s": run.wall_s})
            print(f"      {h * 1e3:6.4g} ms {' ' * 25}" + " ".join(f"{_pct(e[k]):>8s}" for k in MEASURES)
                  + f"   {peak[0]} {peak[2]:.3f} N at t = {peak[1]:.4f} s")
        order = {k: observed_order([r["step_s"] for r in rows], [np.nan if r[k] is None else r[k] for r in rows])
                 for k in MEASURES}
        print(f"      observed order {' ' * 23}" + " ".join(f"{order[k]:8.2f}" for k in MEASURES))
        table[label] = {"runs": rows, "order": order}
    return table


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
