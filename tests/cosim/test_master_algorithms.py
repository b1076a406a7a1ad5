"""The four master algorithms against the exact solution of the mass-spring-damper oscillator."""
import numpy as np
import pytest

from softroll.cosim import (
    EnergyConfig,
    Experiment,
    FmuInstance,
    GaussSeidelConfig,
    IterativeConfig,
    JacobiConfig,
    algorithm_config,
    simulate,
)
from softroll.cosim.algorithms import Coupling, to_ns
from fmus.oscillators import K, M, X0, oscillator, oscillator_exact, two_body, two_body_exact

T = 1.0  # s
OUT = Experiment(stop_time=T, output_interval=0.1, observe=("mass.x", "mass.v"))
EXACT = oscillator_exact(np.linspace(0.0, T, 11))


def max_error(result) -> float:
    return float(np.max(np.abs(result["mass.x"] - EXACT[:, 0])))


@pytest.mark.parametrize("make", [JacobiConfig, GaussSeidelConfig, IterativeConfig], ids=lambda m: m.name)
def test_fixed_step_order(fmus, make):
    system = oscillator(fmus)
    errors = [max_error(simulate(system, make(step_size=h), OUT)) for h in (4e-3, 2e-3, 1e-3)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders >= 0.9), orders
    if make is IterativeConfig:  # trapezoidal coupling: second order
        assert np.all(orders >= 1.9), orders


def test_energy_algorithm_order_in_mean_step(fmus):
    system = oscillator(fmus)
    errors, mean_steps, residuals = [], [], []
    for tol in (1e-4, 2.5e-5, 6.25e-6):
        cfg = EnergyConfig(step_size=1e-3, abs_tolerance=tol, rel_tolerance=0.0, max_step_size=0.05)
        result = simulate(system, cfg, OUT)
        errors.append(max_error(result))
        mean_steps.append(np.mean(result.step_sizes))
        residuals.append(result.bonds["a"].residual)
    order = np.polyfit(np.log(mean_steps), np.log(errors), 1)[0]
    assert order >= 0.9, (order, errors, mean_steps)
    assert mean_steps[0] > 3 * mean_steps[-1]  # the tolerance really drives the step size
    # per-step residual ~ h^2 held at the tolerance: the accumulated residual falls like sqrt(tolerance)
    assert residuals[0] / residuals[1] == pytest.approx(2.0, rel=0.15)
    assert residuals[1] / residuals[2] == pytest.approx(2.0, rel=0.15)


def test_gauss_seidel_differs_from_jacobi_and_is_more_accurate(fmus):
    system = oscillator(fmus)
    jacobi = simulate(system, JacobiConfig(1e-3), OUT)
    for order in (("mass", "spring"), ("spring", "mass")):
        gs = simulate(system, GaussSeidelConfig(1e-3, order=order), OUT)
        assert np.max(np.abs(gs["mass.x"] - jacobi["mass.x"])) > 1e-4
        assert max_error(gs) < max_error(jacobi) / 10
    with pytest.raises(ValueError, match="every instance exactly once"):
        simulate(system, GaussSeidelConfig(1e-3, order=("mass",)), OUT)


def replay_jacobi(system, steps_ns, stop_ns, observe):
    """Jacobi steps of the given lengths, driven by hand through a Coupling: ``observe`` at the end."""
    instances = {}
    try:
        for name, c in system.components.items():
            instances[name] = FmuInstance(c.fmu, name)
            instances[name].set_values(c.parameters)
        coupling = Coupling(system, instances)
        coupling.initialize(0, stop_ns)
        t = 0
        for h in steps_ns:
            coupling.gather()
            for i in range(len(coupling.instances)):
                coupling.set_inputs(i)
                coupling.do_step(i, t, h)
                coupling.get_outputs(i)
            t += h
        return {var: instances[var.split(".")[0]].get_values([var.split(".", 1)[1]])[var.split(".", 1)[1]]
                for var in observe}
    finally:
        for inst in instances.values():
            inst.close()


def test_energy_algorithm_rejects_and_rolls_back(fmus):
    system = oscillator(fmus)
    cfg = EnergyConfig(step_size=0.05, max_step_size=0.05, abs_tolerance=1e-5, rel_tolerance=1e-3)
    experiment = Experiment(stop_time=0.3, output_interval=0.1, observe=("mass.x", "mass.v", "spring.F_a"))
    result = simulate(system, cfg, experiment)
    assert len(result.rejected) >= 2
    starts = np.round(result.step_times * 1e9).astype(np.int64)
    steps = np.round(result.step_sizes * 1e9).astype(np.int64)
    for rejected in result.rejected:
        assert rejected.error > 1.0
        k = np.flatnonzero(starts == round(rejected.time * 1e9))
        assert len(k) == 1 and steps[k[0]] < round(rejected.step_size * 1e9)  # redone shorter
    assert starts[0] == 0 and np.all(starts[1:] == np.cumsum(steps)[:-1])  # contiguous, no gaps
    # the rejected attempts left no trace in the FMUs: plain Jacobi with the accepted steps gives the same, to the
    # bit (the same master's calls with the same numbers on restored states)
    replayed = replay_jacobi(system, steps, to_ns(0.3), experiment.observe)
    for var in ("mass.x", "mass.v", "spring.F_a"):
        assert result[var][-1] == replayed[var], var


def test_iterative_converges_to_the_monolithic_solution(fmus):
    system = two_body(fmus)
    experiment = Experiment(stop_time=T, output_interval=0.05, observe=("mass1.x", "mass2.x"))
    exact = two_body_exact(np.linspace(0.0, T, 21))
    errors = {}
    for cfg in (JacobiConfig(2e-3), IterativeConfig(2e-3), IterativeConfig(2e-3, method="relaxation", relaxation=1.0)):
        result = simulate(system, cfg, experiment)
        errors[cfg.name + getattr(cfg, "method", "")] = np.max(np.abs(result["mass1.x"] - exact[:, 0]))
        if cfg.name == "iterative":
            assert result.unconverged == 0 and result.iterations.min() >= 2
    assert errors["iterativeiqn-ils"] < errors["jacobi"] / 100
    assert errors["iterativerelaxation"] == pytest.approx(errors["iterativeiqn-ils"], rel=1e-6)


def test_iterative_conserves_energy_and_stays_stable_when_stiff(fmus):
    """Undamped and stiff (omega h = 10): Jacobi explodes, the trapezoidal iteration conserves energy."""
    k, h = 1e6, 1e-2
    system = oscillator(fmus, k=k, d=0.0)
    experiment = Experiment(stop_time=0.5, output_interval=h,
                            observe=("mass.kinetic_energy", "spring.potential_energy"))
    e0 = 0.5 * k * X0**2
    iterative = simulate(system, IterativeConfig(h), experiment)
    total = iterative["mass.kinetic_energy"] + iterative["spring.potential_energy"]
    assert np.max(np.abs(total - e0)) < 1e-9 * e0
    assert iterative.unconverged == 0
    jacobi = simulate(system, JacobiConfig(h), experiment)
    assert jacobi["spring.potential_energy"][-1] > 1e6 * e0


def test_outputs_land_exactly_on_requested_times(fmus):
    system = oscillator(fmus)
    times = (0.0, 0.0123, 0.05, 0.1337, 0.25)
    experiment = Experiment(stop_time=0.3, output_times=times, observe=("mass.x",))
    for cfg in (JacobiConfig(0.01), EnergyConfig(step_size=0.01, abs_tolerance=1e-6), IterativeConfig(0.01)):
        result = simulate(system, cfg, experiment)
        assert np.array_equal(result.time, np.array(times))
        ends = set(np.round((result.step_times + result.step_sizes) * 1e9).astype(np.int64))
        assert {to_ns(t) for t in times[1:]} <= ends
        assert to_ns(0.3) in ends
        np.testing.assert_allclose(result["mass.x"], oscillator_exact(np.array(times))[:, 0], atol=2e-2)
    jacobi = simulate(system, JacobiConfig(0.01), experiment)
    grid = {to_ns(0.01 * k) for k in range(1, 31)}
    assert grid <= set(np.round((jacobi.step_times + jacobi.step_sizes) * 1e9).astype(np.int64))  # grid kept


def test_bond_energy_report_and_progress(fmus):
    system = oscillator(fmus, d=0.0)
    seen = []
    result = simulate(system, IterativeConfig(1e-3), OUT, progress=lambda t, stop: seen.append((t, stop)))
    assert len(seen) == 1000 and seen[-1] == (T, T) and all(a[0] < b[0] for a, b in zip(seen, seen[1:]))
    # energy delivered by the spring to the mass = change of the mass's kinetic energy (exact solution) ...
    v_end = oscillator_exact(T, d=0.0)[0, 1]
    bond = result.bonds["a"]
    assert bond.energy == pytest.approx(0.5 * M * v_end**2, rel=1e-3)
    # ... and exactly the kinetic energy the mass FMU gained; the converged trapezoidal coupling loses none
    assert bond.energy_flow_side == pytest.approx(0.5 * M * result["mass.v"][-1] ** 2, rel=1e-9)
    assert bond.energy_effort_side == pytest.approx(bond.energy_flow_side, rel=1e-9)
    # Jacobi's accumulated residual is first order in h
    r = [simulate(system, JacobiConfig(h), OUT).bonds["a"].residual for h in (2e-3, 1e-3)]
    assert r[0] / r[1] == pytest.approx(2.0, rel=0.1)
    assert 0.0 < r[1] < 0.5 * K * X0**2


def test_configs_validate_their_parameters():
    with pytest.raises(ValueError, match="step_size must be > 0 s"):
        JacobiConfig(0.0)
    with pytest.raises(ValueError, match=r"step_size must be in \[min_step_size, max_step_size\]"):
        EnergyConfig(step_size=1.0, max_step_size=0.1)
    with pytest.raises(ValueError, match="method must be 'iqn-ils' or 'relaxation'"):
        IterativeConfig(1e-3, method="newton")
    with pytest.raises(ValueError, match="algorithm must be one of jacobi, gauss-seidel, energy, iterative"):
        algorithm_config("ecco")
    assert algorithm_config("gauss-seidel", step_size=1e-3, order=["b", "a"]).order == ("b", "a")
    with pytest.raises(ValueError, match="output_times must lie in"):
        Experiment(stop_time=1.0, output_times=(2.0,))


def test_energy_algorithm_with_a_gauss_seidel_sweep(fmus):
    """The sweep variant steps the FMUs in order, each reading the latest outputs: a different coupling from
    the ECCO-like Jacobi variant that converges as the tolerance tightens; a wrong order is refused."""
    system = oscillator(fmus)
    errors, mean_steps = [], []
    for tol in (1e-4, 2.5e-5, 6.25e-6):
        cfg = EnergyConfig(step_size=1e-3, abs_tolerance=tol, rel_tolerance=0.0, max_step_size=0.05,
                           order=("spring", "mass"))
        result = simulate(system, cfg, OUT)
        errors.append(max_error(result))
        mean_steps.append(np.mean(result.step_sizes))
    assert errors[0] > errors[1] > errors[2] and mean_steps[0] > 3 * mean_steps[-1]
    jacobi = simulate(system, EnergyConfig(step_size=1e-3, abs_tolerance=6.25e-6, rel_tolerance=0.0,
                                           max_step_size=0.05), OUT)
    assert abs(max_error(jacobi) - errors[-1]) > 1e-5
    with pytest.raises(ValueError, match="order must list every instance exactly once"):
        simulate(system, EnergyConfig(step_size=1e-3, order=("mass",)), OUT)
