"""Case 2 co-simulated from the three FMUs (the master and libcosim) against the monolithic reference.

The reference (``softroll.monolithic``, one implicit BDF2 scheme for layer, disc and controller) is independent of
the master and of the FMU coupling; the co-simulation errors are checked against the issue's targets on a
short run (0.8 s: the disc accelerates to its top speed, 0.22 m/s, and passes six of the Fig. 7 snapshots).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softroll.cosim import CausalityError, System
from softroll.cache import cached_reference
from softroll.compare import compare, nodal_force_errors
from softroll.results import CosimStats
from softroll.run_cosim import run_cosim
from softroll.run_libcosim import run_libcosim
from softroll.scenarios import RollConfig

SHORT = RollConfig(stop_time=0.8)
#: Jacobi at its default 0.5 ms (measured: wrench 1.42 %, its mean 0.16 %, nodal normal 9.7 % and tangential
#: 2.2 %, both at t = 0.5665 s where an edge node enters contact and the controller's lag shifts the patch)
TARGETS = {"x_rel": 0.005, "sinkage_rel": 0.02, "Lz_rel": 0.02, "contact_wrench_rel": 0.02,
           "contact_wrench_mean_rel": 0.003, "normal_force_rel": 0.12, "tangential_force_rel": 0.03}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return cached_reference(SHORT, tmp_path_factory.mktemp("reference_cache"))


@pytest.fixture(scope="module")
def gauss_seidel(fmu_dir):
    """The short run with the default algorithm at its default step (1.25 ms)."""
    return run_cosim(SHORT, "gauss-seidel", fmu_dir=fmu_dir)


def test_without_travel_the_disc_stays_at_rest(fmu_dir):
    # the layer starts in the static equilibrium of the disc and the disc at its pose: nothing may move
    result = run_cosim(RollConfig(travel=0.0, stop_time=0.1, snapshot_times=(0.0, 0.05)), "jacobi", fmu_dir=fmu_dir)
    s = result.series
    sink = s["sinkage"][0]
    assert 3e-4 < sink < 5e-4                                     # the ~0.39 mm of Table I at 49 N
    for name in ("x", "y"):
        assert np.max(np.abs(s[name] - s[name][0])) < 1e-9 * sink, name
    for name in ("theta", "vx", "vy", "omega", "F_c", "F_x", "tau"):
        assert np.max(np.abs(s[name])) < 1e-9, name
    np.testing.assert_allclose(s["F_y"], 5.0 * 9.81, rtol=1e-9)   # the layer carries the weight m g
    start, later = result.snapshots
    assert (start.t, later.t) == (0.0, 0.05)
    assert np.sum(start.Fn) == pytest.approx(5.0 * 9.81, rel=0.01)  # radial node forces, about vertical
    np.testing.assert_allclose(later.Fn, start.Fn, rtol=0, atol=1e-9 * np.max(start.Fn))


@pytest.mark.slow
def test_short_cosimulation_matches_the_reference(fmu_dir, reference):
    result = run_cosim(SHORT, "jacobi", fmu_dir=fmu_dir)
    assert result.engine == "cosim" and set(result.series) >= set(reference.series)
    assert [s.t for s in result.snapshots] == [s.t for s in reference.snapshots] == [0.0, 0.3652, 0.4441, 0.5017,
                                                                                      0.5665, 0.6451, 0.7473]
    stats = result.cosim
    assert isinstance(stats, CosimStats) and result.algorithm == stats.algorithm == "jacobi"
    assert stats.rejected_steps == 0
    assert stats.macro_steps == result.steps == len(stats.step_sizes) == len(result.series["t"]) - 1
    # n positive terms, each rounded from its nanoseconds: at most n eps of their sum
    sum_round_off = len(stats.step_sizes) * np.finfo(float).eps * SHORT.stop_time
    assert np.sum(stats.step_sizes) == pytest.approx(SHORT.stop_time, abs=sum_round_off)
    assert {0.3652, 0.5665} <= set(result.series["t"])           # the master landed on the snapshot times
    assert [b.name for b in stats.bonds] == ["contact_x", "contact_y", "contact_rz", "actuator"]
    nodes = result.series["contact_nodes"]                       # an Integer FMU output, recorded every step
    assert np.array_equal(nodes, np.round(nodes)) and nodes[0] == reference.series["contact_nodes"][0] >= 5
    errors = compare(result, reference)
    for key, limit in TARGETS.items():
        assert errors[key] <= limit, (key, errors)


@pytest.mark.slow
def test_short_gauss_seidel_contact_wrench_within_one_percent(gauss_seidel, reference):
    # the default algorithm and step (1.25 ms): the resultant contact wrench within 1 % of m g at every
    # communication point (measured 0.75 %; the reference's own at 1.25 ms, against 0.156 ms, is 1.1 %: the
    # F_y jumps where nodes enter contact), its time mean within 0.15 % (measured 0.078 %)
    errors = compare(gauss_seidel, reference)
    assert errors["contact_wrench_rel"] <= 0.01, errors
    assert errors["contact_wrench_mean_rel"] <= 0.0015, errors
    assert errors["x_rel"] <= 0.0005 and errors["sinkage_rel"] <= 0.01, errors
    # the nodal normal forces: 5.5 % at t = 0.5665 s, where node 116 enters contact (the reference at 1.25 ms
    # is 4.7 % off its own converged value there), 2.4 % at 0.4441 s (node 94 entering); 0.2 % or less at the
    # other times
    assert errors["normal_force_rel"] <= 0.07, errors


@pytest.mark.slow
def test_short_gauss_seidel_tangential_forces_follow_the_reference(gauss_seidel, reference):
    # the SoftLayer FMU counts the disc's whole motion in its friction springs (LayerStepper.step carries
    # what its held-twist step did not): without it, front node 138 slipped on entering contact at 0.729 s
    # and locked in +1.3 / -2.3 N with node 137 (29.7 % of the largest normal nodal force)
    late = [r for r in nodal_force_errors(gauss_seidel, reference) if r["t"] == 0.7473]
    assert late and late[0]["tangential_rel"] <= 0.01, late


@pytest.mark.slow
def test_libcosim_fixed_step_reproduces_the_reference_and_the_master(fmu_dir, reference):
    # libcosim's fixed-step algorithm from the written OspSystemStructure.xml (BaseStepSize 1 ms), 0.8 s;
    # the master's Jacobi is libcosim's algorithm, so without snapshot landings both agree to the last bit
    lib = run_libcosim(SHORT, 1e-3, "fixedStep", fmu_dir=fmu_dir)
    assert lib.steps == 800 and lib.series["t"][-1] == pytest.approx(0.8, abs=1e-12)
    errors = compare(lib, reference)
    assert errors["x_rel"] <= 0.02 and errors["sinkage_rel"] <= 0.02, errors
    ours = run_cosim(RollConfig(stop_time=0.8, snapshot_times=()), "jacobi", 1e-3, fmu_dir=fmu_dir)
    # the same calls with the same numbers on the same FMUs: the same bits (were they an ulp apart somewhere, the
    # layer's Newton solves could part them up to their tolerance, far above any round-off bound)
    for name in ("x", "y", "theta", "F_c", "F_y"):
        np.testing.assert_array_equal(ours.series[name], lib.series[name], err_msg=name)


def test_disc_velocity_straight_onto_the_layer_nodes_is_refused(fmu_dir, fmus):
    # No contact compliance: the disc's velocity imposed straight on kinematically driven layer nodes, whose
    # velocity is fed back to the disc. Both ends of the bond impose flow: the derivative causality that the
    # paper removes with the penalty interface. It is refused before any FMU is loaded, and the message says
    # why (bond causality is checked before the units, which do not match either).
    system = System("disc_on_nodes")
    system.add_component("disc", fmu_dir / "Disc.fmu")
    system.add_component("nodes", fmus["KinematicNode"])
    system.add_bond("contact_x", effort=("nodes.v", "disc.contact.F_x"), flow=("disc.contact.v_x", "nodes.v_in"))
    with pytest.raises(CausalityError, match="both sides impose flow.*derivative causality"):
        system.validate()
    # the same bond between two flow sources whose units agree is refused as derivative causality
    system = System("nodes_on_nodes")
    system.add_component("disc_rim", fmus["KinematicNode"])
    system.add_component("nodes", fmus["KinematicNode"])
    system.add_bond("contact_x", effort=("nodes.v", "disc_rim.v_in"), flow=("disc_rim.v", "nodes.v_in"))
    with pytest.raises(CausalityError, match="both sides impose flow.*derivative causality"):
        system.validate()


def test_reference_cache_reloads_the_same_run(tmp_path):
    config = RollConfig(stop_time=0.02, snapshot_times=(0.01,))
    first = cached_reference(config, tmp_path)
    again = cached_reference(config, tmp_path)
    assert first.cached is False and again.cached is True
    assert again.cache_file == first.cache_file and again.cache_file.startswith(str(tmp_path))
    for name, values in first.series.items():
        np.testing.assert_array_equal(again.series[name], values, err_msg=name)
    np.testing.assert_array_equal(again.snapshots[0].Fn, first.snapshots[0].Fn)
    assert again.snapshots[0].t_ns == first.snapshots[0].t_ns == 10_000_000
    energy, reloaded = dataclasses.asdict(first.energy), dataclasses.asdict(again.energy)
    assert reloaded.pop("dissipated_by") == pytest.approx(energy.pop("dissipated_by"))
    assert reloaded == pytest.approx(energy)
    other = cached_reference(RollConfig(stop_time=0.02, snapshot_times=(0.01,), kp=4000.0), tmp_path)
    assert other.cached is False                                   # another parameter, another entry
    assert len(list(tmp_path.glob("reference_*.npz"))) == 2
