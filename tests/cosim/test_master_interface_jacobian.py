"""The interface-Jacobian master on two masses joined by a stiff spring-damper, against the exact solution.

k = 1e4 N/m, d = 1e3 N s/m between 1 kg and 2 kg: the damper's coupling rate d (1/m1 + 1/m2) = 1500 1/s makes
every explicit coupling diverge above about 1 ms, while the motion itself (the spring relaxing through the
damper at k/d = 10 1/s, and the two masses' drift) is smooth. The exact solution is the matrix exponential of
the monolithic ODE (``fmus/oscillators.py``), independent of the FMUs and the master.
"""
from __future__ import annotations

import shutil
import warnings
import zipfile

import numpy as np
import pytest

from softroll.cosim import Experiment, GaussSeidelConfig, InterfaceJacobianConfig, IterativeConfig, JacobiConfig, simulate
from fmus.oscillators import TWO, two_body, two_body_exact

STIFF = dict(TWO, k=1e4, d=1e3)
T = 0.5  # s
OUT = Experiment(stop_time=T, output_interval=0.05, observe=("mass1.x", "mass2.x", "mass1.v", "mass2.v"))
EXACT = two_body_exact(np.linspace(0.0, T, 11), STIFF)
STEPS = (8e-3, 4e-3, 2e-3)  # s


def max_error(result, names=("mass1.x", "mass2.x", "mass1.v", "mass2.v")) -> float:
    columns = {"mass1.x": 0, "mass2.x": 1, "mass1.v": 2, "mass2.v": 3}
    return max(float(np.max(np.abs(result[name] - EXACT[:, columns[name]]))) for name in names)


def test_stable_and_second_order_where_jacobi_and_gauss_seidel_diverge(fmus):
    system = two_body(fmus, STIFF)
    for h in STEPS:
        for explicit in (JacobiConfig(h), GaussSeidelConfig(h)):
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                error = max_error(simulate(system, explicit, OUT))
            assert not error < 1.0, (explicit, error)          # diverged: the motion is 0.2 m, 0.3 m/s
    results = [simulate(system, InterfaceJacobianConfig(h), OUT) for h in STEPS]
    errors = np.array([max_error(r, ("mass1.x", "mass2.x")) for r in results])
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all(errors < 1e-5), errors
    assert np.all(orders >= 1.9), (errors, orders)                # trapezoidal coupling: second order
    # the velocities carry the unresolved fast mode (1500 1/s), which the trapezoidal coupling damps by
    # |1 - z/2| / (1 + z/2), z = 1500 h, per step (not to zero at once: it is A-, not L-stable): bounded
    assert max_error(results[0]) < 1e-2 and max_error(results[-1]) < 1e-4
    assert results[0].unconverged == 0
    assert np.max(results[0].iterations) <= 3                     # linear: one Newton step, then the check


def test_it_converges_to_the_iterative_masters_fixed_point(fmus):
    """Newton on the same coupling as ``iterative``: the same answer where both converge tightly."""
    system = two_body(fmus, STIFF)
    newton = simulate(system, InterfaceJacobianConfig(4e-3, rel_tolerance=1e-12, abs_tolerance=1e-13), OUT)
    fixed_point = simulate(system, IterativeConfig(4e-3, rel_tolerance=1e-12, abs_tolerance=1e-13,
                                                   max_iterations=200), OUT)
    assert fixed_point.unconverged == 0 and newton.unconverged == 0
    for name in OUT.observe:
        np.testing.assert_allclose(newton[name], fixed_point[name], rtol=0, atol=1e-10)


def test_a_reused_jacobian_keeps_the_accuracy_of_a_linear_system(fmus):
    system = two_body(fmus, STIFF)
    every = simulate(system, InterfaceJacobianConfig(4e-3), OUT)
    reused = simulate(system, InterfaceJacobianConfig(4e-3, jacobian_interval=25), OUT)
    assert reused.unconverged == 0
    assert max_error(reused) == pytest.approx(max_error(every), rel=1e-3)
    assert reused.iterations.sum() <= every.iterations.sum()


def test_an_fmu_without_state_handling_is_refused_by_name(fmus, tmp_path):
    plain = tmp_path / "PointMass.fmu"
    with zipfile.ZipFile(fmus["PointMass"]) as src, zipfile.ZipFile(plain, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'canGetAndSetFMUstate="true"', b'canGetAndSetFMUstate="false"')
            dst.writestr(item, data)
    system = two_body({**fmus, "PointMass": plain}, STIFF)
    with pytest.raises(ValueError, match=r"algorithm 'interface-jacobian' needs fmi2GetFMUstate.*"
                                         r"not supported by: mass1, mass2"):
        simulate(system, InterfaceJacobianConfig(4e-3), OUT)
    shutil.rmtree(tmp_path, ignore_errors=True)


@pytest.mark.parametrize("field, value, message", [
    ("step_size", 0.0, "step_size must be > 0 s"),
    ("step_size", float("inf"), "step_size must be finite and > 0 s, got inf"),
    ("coupling", "mid", "coupling must be 'trapezoidal' or 'end'"),
    ("jacobian_interval", 0, "jacobian_interval must be an integer >= 1"),
    ("perturbation", 0.5, r"perturbation must be in \(0, 0.01\]"),
    ("max_iterations", 0, "max_iterations must be an integer >= 1"),
    ("max_iterations", 2.5, "max_iterations must be an integer >= 1, got 2.5"),
    ("jacobian_interval", True, "jacobian_interval must be an integer >= 1, got True"),
    ("rel_tolerance", float("nan"), "abs_tolerance and rel_tolerance must be finite and >= 0"),
    ("abs_tolerance", float("inf"), "abs_tolerance and rel_tolerance must be finite and >= 0"),
    ("mean_signals", "controller.actuator.x", "mean_signals must be a tuple of input names"),
])
def test_bad_settings_are_refused_with_their_range(field, value, message):
    settings = {"step_size": 1e-3, field: value}
    with pytest.raises(ValueError, match=message):
        InterfaceJacobianConfig(**settings)


def test_mean_signals_must_name_connected_inputs(fmus):
    system = two_body(fmus, STIFF)
    with pytest.raises(ValueError, match="not connected inputs: mass1.nothing, spring"):
        simulate(system, InterfaceJacobianConfig(4e-3, mean_signals=("mass1.nothing", "spring")), OUT)


def test_under_the_energy_error_control_the_tolerance_sets_the_step_and_the_order_holds(fmus):
    """energy=EnergyConfig(...): the step from the bonds' energy residual of each solved step. A quarter of the
    tolerance halves the mean step (the residual grows as h^2) and quarters the error (second order); the
    first step, 20 ms, is too long and is redone."""
    from softroll.cosim import EnergyConfig

    system = two_body(fmus, STIFF)
    runs = [simulate(system, InterfaceJacobianConfig(0.02, energy=EnergyConfig(
        min_step_size=1e-5, max_step_size=0.05, abs_tolerance=tol, rel_tolerance=0.0)), OUT)
        for tol in (1e-3, 2.5e-4, 6.25e-5)]
    errors = np.array([max_error(r, ("mass1.x", "mass2.x")) for r in runs])
    means = np.array([np.mean(r.step_sizes) for r in runs])
    np.testing.assert_allclose(means[:-1] / means[1:], 2.0, rtol=0.1)
    order = np.polyfit(np.log(means), np.log(errors), 1)[0]
    assert order >= 1.9, (order, errors, means)
    assert all(r.rejected and r.rejected[0].time == 0.0 and r.rejected[0].step_size == 0.02 for r in runs)
    assert all(r.unconverged == 0 for r in runs)


def test_the_energy_control_starts_from_step_size_within_its_bounds():
    from softroll.cosim import EnergyConfig

    assert InterfaceJacobianConfig(0.02, energy=EnergyConfig(max_step_size=0.05)).energy.step_size == 0.02
    with pytest.raises(ValueError, match=r"step_size must be in \[min_step_size, max_step_size\]"):
        InterfaceJacobianConfig(0.2, energy=EnergyConfig(max_step_size=0.05))
    with pytest.raises(ValueError, match="max_step_size must be finite and > 0 s, got inf"):
        EnergyConfig(max_step_size=float("inf"))
