"""Hostile runs that used to end with exit 0 and impossible results, and the guards that now stop them:

* ``softroll roll --engine cosim --algorithm energy --step 0.5 --stop-time 1.2`` (the disc ended at x = 4.73 m
  with 2.6 MJ created) and Gauss-Seidel at ``--step 0.05`` (the disc ended 632 mm in the air): the run's
  physics watch stops them with ``cosim.DivergenceError``, exit 1 and a one-line cause;
* ``settle --weight 1e4`` (a 25.8 mm sinkage in a 5 mm layer): the static solver refuses the load, naming it;
* ``doStep(0, 1e300)`` on the layer (never returned): refused before any internal step;
* a disc rolled past the layer's end: stated once, as a warning;
* a step whose power bonds create energy: rejected by the energy algorithm whatever its residual says.
"""
from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from softroll.controller import PDGains, RestToRestTrajectory, TrajectoryController
from softroll.cosim import DivergenceError, EnergyConfig, Experiment, FmuCallError, FmuInstance, System, simulate
from softroll.disc import DiscParameters
from softroll.softlayer import ContactParameters, LayerModel, LayerParameters, solve_static
from softroll.softlayer.dynamics import MAX_SUBSTEPS, LayerStepper
from softroll.softlayer.validity import (MAX_INDENTATION, ExcessiveIndentationError, LayerEdgeWarning, ModelRangeError, clearance,
                                indentation)
from softroll.cli import main
from softroll.monolithic import MonolithicReference
from softroll.run_cosim import CaseWatch, run_cosim
from softroll.scenarios import RollConfig, SettleConfig
from softroll.settle import run_settle
from softroll.table1 import run_table1

LAYER, CONTACT = LayerParameters(), ContactParameters()
R = 0.05
H = LAYER.thickness
LIMIT = MAX_INDENTATION * H


# -- the small-strain range: statics and settle ----------------------------------------------------------
def test_the_static_solver_refuses_a_load_beyond_the_small_strain_range_and_names_it():
    with pytest.raises(ExcessiveIndentationError) as caught:
        solve_static(LayerModel(LAYER), CONTACT, R, LAYER.length / 2, 1e4)
    error = caught.value
    assert isinstance(error, ModelRangeError) and isinstance(error, ValueError)
    message = str(error)
    assert message.startswith("a load of 10000 N sinks the disc ") and "into the layer already at 1250 N of it" in message
    assert "beyond 25% of its 5 mm thickness (1.25 mm), the range of the small-strain model" in message
    assert "the largest load within that range is about" in message and "\n" not in message


def test_table1_stays_within_the_range_and_is_unchanged():
    table = run_table1()
    assert [round(r.model_mm, 4) for r in table.rows][-1] < LIMIT * 1e3      # 98.1 N: 0.61 mm of 1.25 mm
    # a load just past the range is refused: about 283 N
    solve_static(LayerModel(LAYER), CONTACT, R, LAYER.length / 2, 250.0)
    with pytest.raises(ExcessiveIndentationError, match="a load of 300 N sinks the disc 1.301 mm into the layer"):
        solve_static(LayerModel(LAYER), CONTACT, R, LAYER.length / 2, 300.0)


def test_settle_with_a_weight_beyond_the_range_stops_before_the_dynamics():
    start = time.perf_counter()
    with pytest.raises(ModelRangeError, match="a load of 10000 N sinks the disc"):
        run_settle(SettleConfig(weight=1e4))
    assert time.perf_counter() - start < 5.0             # the static check comes first, not 30 s of dynamics


def test_settle_weight_1e4_exits_nonzero_with_the_load_named(tmp_path, capsys):
    code = main(["settle", "--weight", "1e4", "--quiet", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 1, err                                 # the CLI: a model driven out of its range fails the run
    assert len(err.splitlines()) == 1 and "ExcessiveIndentationError: a load of 10000 N sinks the disc" in err


def test_the_reference_refuses_a_pose_beyond_the_range_and_names_the_load():
    ref = MonolithicReference(LAYER, CONTACT, DiscParameters(mass=5.0, radius=R))
    ref.start_touching(0.125)
    ref.q[1] -= 2 * LIMIT                                 # as if a step had driven the disc that deep
    with pytest.raises(ExcessiveIndentationError, match=r"^at t = 0.001 s, the disc of weight 49.05 N: disc pose "):
        ref.step(1e-3)


# -- the layer's step: refused when it needs unboundedly many substeps ----------------------------------------
def _stepper(**kwargs) -> LayerStepper:
    return LayerStepper(LAYER, CONTACT, R, kwargs.get("max_substep", 1.25e-3))


def test_a_1e300_s_layer_step_is_refused_before_any_substep():
    stepper = _stepper()
    stepper.set_equilibrium(0.125, 49.05)
    before = stepper.get_state()
    pose = np.array([0.125, H + R - 4e-4, 0.0])
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"dt = 1e\+300 s needs about 8e\+302 internal steps of at most "
                                         r"max_substep = 0.00125 s, more than the 10000 a step may take"):
        stepper.step(1e300, pose, np.zeros(3))
    assert time.perf_counter() - start < 0.5
    after = stepper.get_state()
    np.testing.assert_array_equal(after["integrator"]["u"], before["integrator"]["u"])   # nothing ran
    assert after["integrator"]["h_prev"] is None


def test_the_substep_limit_is_inclusive():
    stepper = _stepper(max_substep=1e-3)
    assert stepper.substeps(MAX_SUBSTEPS * 1e-3) == MAX_SUBSTEPS
    assert stepper.substeps(2.5e-3) == 3 and stepper.substeps(1e-3) == 1 and stepper.substeps(1e-9) == 1
    with pytest.raises(ValueError, match="needs 10001 internal steps"):
        stepper.substeps((MAX_SUBSTEPS + 1) * 1e-3)
    with pytest.raises(ValueError, match="internal steps"):
        stepper.substeps(float("inf"))


def test_the_layer_fmu_refuses_do_step_1e300_fast(fmu_dir):
    layer = FmuInstance(fmu_dir / "SoftLayer.fmu", "softlayer")
    try:
        layer.setup_experiment(0.0)
        layer.enter_initialization_mode()
        layer.exit_initialization_mode()
        start = time.perf_counter()
        with pytest.raises(FmuCallError, match="fmi2DoStep") as caught:
            layer.do_step(0.0, 1e300)
        assert time.perf_counter() - start < 5.0
        assert "internal steps" in str(caught.value)
    finally:
        layer.close()


# -- the disc leaving the layer's ends: one warning -----------------------------------------------------------
def test_the_layer_stepper_states_once_that_the_disc_left_the_layer():
    stepper = _stepper()
    pose = np.array([0.245, H + R + 1e-3, 0.0])           # hovering 1 mm above the surface, moving along +x
    twist = np.array([0.1, 0.0, 0.0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(10):                               # 0.245 m -> 0.255 m in 10 ms steps
            stepper.step(0.01, pose, twist)
            pose = pose + twist * 0.01
    edge = [w for w in caught if issubclass(w.category, LayerEdgeWarning)]
    assert len(edge) == 1 and str(edge[0].message) == stepper.left_layer
    assert str(edge[0].message).startswith("the disc left the layer past its end at x = 0.25 m: its centre is at x = ")


def test_the_reference_states_once_that_a_disc_rolled_off_the_layers_end():
    """The trajectory runs 5 mm past the end: the disc rolls over the end and stays on its corner."""
    ref = MonolithicReference(LAYER, CONTACT, DiscParameters(mass=5.0, radius=R),
                              TrajectoryController(RestToRestTrajectory(0.24, 0.015, 0.1), PDGains(5000.0, 300.0)))
    ref.start_at_equilibrium(0.24)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(160):
            ref.step(1.25e-3)
    edge = [w for w in caught if issubclass(w.category, LayerEdgeWarning)]
    assert ref.q[0] > LAYER.length and len(edge) == 1
    assert str(edge[0].message).startswith("the disc left the layer at t = 0.07625 s past its end at x = 0.25 m")


def test_past_an_end_the_indentation_is_that_of_the_rim_above_the_end():
    over = (0.1, H + R - 1e-3, 0.0)
    assert indentation(LAYER, R, over) == pytest.approx(1e-3)
    past = (LAYER.length + 0.03, H + R - 1e-3, 0.0)       # 30 mm past the end: the rim above it is 10 mm higher
    assert indentation(LAYER, R, past) == pytest.approx(1e-3 - (R - np.sqrt(R**2 - 0.03**2)))
    assert indentation(LAYER, R, (-R, 0.0, 0.0)) == -np.inf      # beyond the layer: nothing to indent
    assert clearance(LAYER, R, (0.1, H + R + 0.632, 0.0)) == pytest.approx(0.632)


# -- the co-simulation's physics watch ----------------------------------------------------------------------
def _start_values(config: RollConfig) -> dict:
    return {"disc.contact.x": config.x0, "disc.contact.y": H + R - 4e-4, "disc.contact.theta": 0.0,
            "disc.kinetic_energy": 0.0, "softlayer.elastic_energy": 7.6e-3, "softlayer.dissipated_energy": 0.0}


class _Bond:
    def __init__(self, energy):
        self.energy = energy


@pytest.mark.parametrize("change, cause", [
    ({"disc.contact.x": 4.73}, "the disc left the layer past its end at x = 0.25 m: its centre is at x = 4.73 m"),
    ({"disc.contact.y": H + R + 0.632}, "the disc flew off the layer: its lowest point is 632 mm above the undeformed "
                                        "surface"),
    ({"disc.kinetic_energy": 2.6e6}, "energy created: 2.6e+06 J, more than 10% of the run's energy budget"),
    ({"disc.kinetic_energy": float("nan")}, "not finite: disc.kinetic_energy = nan"),
])
def test_the_case_watch_names_what_is_impossible(change, cause):
    config = RollConfig()
    watch = CaseWatch(config)
    start = _start_values(config)
    assert watch(0.0, start, {"actuator": _Bond(0.0)}) is None
    assert watch(0.1, {**start, "disc.kinetic_energy": 0.01}, {"actuator": _Bond(0.0105)}) is None   # sane
    message = watch(0.2, {**start, **change}, {"actuator": _Bond(0.02)})
    assert message is not None and message.startswith(cause) and "\n" not in message


def test_energy_algorithm_at_a_half_second_step_stops_with_a_divergence(fmu_dir):
    config = RollConfig(stop_time=1.2)
    with pytest.raises(DivergenceError) as caught:
        run_cosim(config, "energy", 0.5, fmu_dir=fmu_dir)
    error = caught.value
    assert str(error).startswith("energy co-simulation diverged at t = 0.12 s, macro step 40 ms (step_size 500 ms): "
                                 "energy created: ")
    assert error.algorithm == "energy" and error.time == pytest.approx(0.12) and "\n" not in str(error)
    series = error.partial.values
    assert np.all(np.abs(series["disc.contact.x"] - config.x0) < 0.02)      # stopped long before x = 4.73 m


def test_gauss_seidel_at_50_ms_stops_with_a_divergence(fmu_dir):
    with pytest.raises(DivergenceError, match=r"^gauss-seidel co-simulation diverged at t = 0.1 s, macro step 20 ms "
                                              r"\(step_size 50 ms\): energy created: "):
        run_cosim(RollConfig(stop_time=1.2), "gauss-seidel", 0.05, fmu_dir=fmu_dir)


def test_roll_energy_at_half_a_second_exits_1_with_a_one_line_cause(softroll_env, tmp_path, capsys):
    code = main(["roll", "--engine", "cosim", "--algorithm", "energy", "--step", "0.5", "--stop-time", "1.2",
                 "--quiet", "--no-animation", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and "DivergenceError: energy co-simulation diverged at t = 0.12 s" in err[0]


# -- the energy algorithm rejects an energy-creating step, whatever its residual -----------------------------
def _active_spring(fmus) -> System:
    """A very heavy mass at 1 m/s (flow side) on a spring of negative stiffness (effort side, grounded): in the
    sweep spring -> mass, the mass receives the spring's step-end force over the whole step, more than the
    spring delivered; its velocity hardly changes, so the energy residual h |P_effort - P_flow| is ~0."""
    s = System("active_spring")
    s.add_component("mass", fmus["PointMass"], {"m": 1e6, "x0": 0.0, "v0": 1.0})
    s.add_component("spring", fmus["SpringDamper"], {"k": -100.0, "d": 0.0, "s0": 0.0})
    s.add_bond("a", effort=("spring.F_a", "mass.F"), flow=("mass.v", "spring.v_a"))
    return s


def test_the_energy_algorithm_rejects_a_step_whose_bonds_create_energy(fmus):
    system = _active_spring(fmus)
    experiment = Experiment(stop_time=1.0, observe=("mass.x", "mass.v"))

    def config(**kwargs):
        return EnergyConfig(step_size=0.1, min_step_size=1e-4, max_step_size=0.1, abs_tolerance=1e-3,
                            rel_tolerance=0.0, order=("spring", "mass"), **kwargs)

    blind = simulate(system, config(reject_created=False), experiment)
    assert not blind.rejected and blind.bonds["a"].created > 4.0          # 10 steps of 0.1 s, 5 J created
    guarded = simulate(system, config(), experiment)
    first = guarded.rejected[0]
    assert (first.time, first.step_size, first.reason) == (0.0, 0.1, "created")
    assert first.error < 1.0 and first.created == pytest.approx(0.5, rel=1e-3)   # residual fine, 0.5 J created
    assert all(r.reason == "created" and r.error <= 1.0 for r in guarded.rejected)
    assert guarded.bonds["a"].created < blind.bonds["a"].created / 20
    assert guarded.step_sizes.max() < 0.01                                # redone at the steps that do not create


def test_libcosim_results_are_checked_for_impossible_poses_afterwards():
    from softroll.run_libcosim import _check_poses

    t = np.array([0.0, 1e-3, 2e-3])
    series = {"t": t, "x": np.array([0.075, 0.08, 4.73]), "y": np.full(3, H + R - 4e-4), "theta": np.zeros(3)}
    with pytest.raises(DivergenceError, match=r"^libcosim-fixedStep co-simulation diverged at t = 0.002 s, macro step "
                                              r"1 ms: the disc left the layer past its end at x = 0.25 m"):
        _check_poses(RollConfig(), series, "libcosim-fixedStep", 1e-3)
    series["x"][2] = 0.09
    _check_poses(RollConfig(), series, "libcosim-fixedStep", 1e-3)         # on the layer: nothing to say
