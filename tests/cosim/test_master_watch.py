"""The master's run watch: the ``Experiment.monitor`` hook, the energy watch on the power bonds, the bonds'
created energy and throughput, and DivergenceError."""
import pickle

import numpy as np
import pytest

from softroll.cosim import DivergenceError, EnergyConfig, Experiment, GaussSeidelConfig, JacobiConfig, simulate
from fmus.oscillators import oscillator

OBSERVE = ("mass.x", "mass.v", "mass.kinetic_energy", "spring.potential_energy")


def test_the_monitor_sees_every_step_end_and_its_cause_stops_the_run(fmus):
    seen = []

    def monitor(t, values, bonds):
        seen.append((t, dict(values), bonds["a"]))
        return "mass.x went negative" if values["mass.x"] < 0 else None

    experiment = Experiment(stop_time=1.0, output_interval=0.5, observe=OBSERVE, monitor=monitor)
    with pytest.raises(DivergenceError) as caught:
        simulate(oscillator(fmus), JacobiConfig(1e-2), experiment)
    error = caught.value
    # the oscillator (omega = 10 rad/s) first crosses x = 0 after a quarter period, 0.157 s
    assert error.algorithm == "jacobi" and error.time == pytest.approx(0.16) and error.step_size == pytest.approx(1e-2)
    assert str(error) == "jacobi co-simulation diverged at t = 0.16 s, macro step 10 ms: mass.x went negative"
    assert error.bond is None and "\n" not in str(error)
    assert isinstance(error, RuntimeError)
    copy = pickle.loads(pickle.dumps(error))                    # e.g. out of a worker process
    assert str(copy) == str(error) and copy.time == error.time and copy.partial is None
    assert seen[0][0] == 0.0 and [round(t, 9) for t, _, _ in seen[1:]] == [round(0.01 * k, 9) for k in range(1, 17)]
    assert set(seen[-1][1]) == set(OBSERVE)                     # every observed variable, not only the recorded
    assert seen[-1][2].throughput > 0 and seen[-1][2].created == pytest.approx(
        seen[-1][2].energy_flow_side - seen[-1][2].energy_effort_side)
    partial = error.partial                                      # what was recorded up to the divergence
    np.testing.assert_array_equal(partial.time, [0.0])          # outputs every 0.5 s: only the start
    assert len(partial.step_sizes) == 16 and partial.bonds["a"].throughput == seen[-1][2].throughput


def test_a_monitor_returning_none_changes_nothing(fmus):
    experiment = Experiment(stop_time=0.5, output_interval=0.1, observe=OBSERVE)
    plain = simulate(oscillator(fmus), GaussSeidelConfig(1e-2), experiment)
    watched = simulate(oscillator(fmus), GaussSeidelConfig(1e-2),
                       Experiment(stop_time=0.5, output_interval=0.1, observe=OBSERVE, monitor=lambda *a: None,
                                  max_created_energy=1.0, created_energy_floor=1.0))
    for name in OBSERVE:
        np.testing.assert_array_equal(plain[name], watched[name])
    assert plain.bonds == watched.bonds


def test_the_energy_watch_stops_a_run_whose_coupling_creates_energy(fmus):
    """Held-input Jacobi on the damped oscillator is explicit Euler: stable below h = 2 zeta / omega = 5 ms,
    unstable above. At 10 ms the energy grows a hundredfold in 10 s while x looks like an oscillation."""
    system = oscillator(fmus)
    watch = dict(max_created_energy=0.1, created_energy_floor=0.05)         # 10 % of the initial 0.5 J
    stable = simulate(system, JacobiConfig(1e-3), Experiment(stop_time=10.0, observe=("mass.x",), **watch))
    bond = stable.bonds["a"]
    assert 0 < bond.created < 0.02 * bond.throughput                  # a stable coupling creates little
    with pytest.raises(DivergenceError, match=r"jacobi co-simulation diverged at t = \S+ s, macro step 10 ms: "
                                              r"power bond 'a' created \S+ J, beyond 0.05 J \+ 0.1 x the \S+ J it "
                                              r"carried") as caught:
        simulate(system, JacobiConfig(1e-2), Experiment(stop_time=10.0, observe=("mass.x",), **watch))
    assert caught.value.bond == "a" and caught.value.time < 10.0
    unwatched = simulate(system, JacobiConfig(1e-2), Experiment(stop_time=10.0, observe=("mass.x",)))
    assert np.max(np.abs(unwatched["mass.x"])) > 10 * 0.1           # what the watch stopped: amplitude x 10


def test_the_divergence_names_the_nominal_step_of_an_adaptive_algorithm(fmus):
    experiment = Experiment(stop_time=1.0, output_interval=0.05, observe=OBSERVE,
                            monitor=lambda t, values, bonds: "stop" if t >= 0.1 else None)
    with pytest.raises(DivergenceError, match=r"^energy co-simulation diverged at t = 0.1\d* s, macro step \S+ ms "
                                              r"\(step_size 1 ms\): stop$"):
        simulate(oscillator(fmus), EnergyConfig(step_size=1e-3, abs_tolerance=1e-6), experiment)


def test_a_monitor_may_refuse_the_initial_state(fmus):
    experiment = Experiment(stop_time=1.0, observe=OBSERVE,
                            monitor=lambda t, values, bonds: f"x0 = {values['mass.x']:g} m" if t == 0 else None)
    with pytest.raises(DivergenceError, match=r"^jacobi co-simulation diverged at t = 0 s, before the first step: "
                                              r"x0 = 0.1 m$") as caught:
        simulate(oscillator(fmus), JacobiConfig(1e-2), experiment)
    assert caught.value.step_size == 0 and len(caught.value.partial.step_sizes) == 0


@pytest.mark.parametrize("kwargs, message", [
    (dict(monitor=3), "monitor must be callable"),
    (dict(max_created_energy=-0.1), "max_created_energy must be >= 0"),
    (dict(max_created_energy=float("nan")), "max_created_energy must be >= 0"),
    (dict(created_energy_floor=-1.0), "created_energy_floor must be >= 0 J"),
])
def test_the_watch_settings_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Experiment(stop_time=1.0, **kwargs)
