"""Observers of ``cosim.simulate`` (as libcosim's ``add_observer``): the recorders, the monitor, the energy watch
and progress are observers, and a new one is given to ``simulate`` without changing it. Checked on the damped
oscillator of the test FMUs."""
import numpy as np
import pytest

from softroll.cosim import DivergenceError, Experiment, GaussSeidelConfig, JacobiConfig, Observer, Run, simulate
from fmus.oscillators import oscillator

OBSERVE = ("mass.x", "mass.v")


class Counter(Observer):
    """Counts the calls and keeps the times it saw, and the mass's position read through the run's instances."""

    def __init__(self):
        self.started_at, self.times, self.steps, self.finished_at, self.x = None, [], [], None, []

    def started(self, run: Run) -> None:
        self.started_at = run.time
        self.refs = run.instances["mass"].refs(["x"], "Real")

    def stepped(self, run: Run, h_ns: int) -> None:
        self.times.append(run.time)
        self.steps.append(h_ns)
        self.x.append(float(run.instances["mass"].get(self.refs)[0]))

    def finished(self, run: Run) -> None:
        self.finished_at = run.time


def test_an_observer_sees_the_start_every_accepted_step_and_the_end(fmus):
    counter = Counter()
    result = simulate(oscillator(fmus), GaussSeidelConfig(1e-2),
                      Experiment(stop_time=0.2, output_interval=1e-2, observe=OBSERVE), observers=(counter,))
    assert counter.started_at == 0.0 and counter.finished_at == pytest.approx(0.2)
    assert counter.steps[0] == 0 and all(h == 10_000_000 for h in counter.steps[1:])      # 10 ms in ns
    np.testing.assert_allclose(counter.times, result.time, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(counter.x, result["mass.x"])            # what it read is what was recorded


def test_observers_change_nothing_of_the_result(fmus):
    experiment = Experiment(stop_time=0.3, output_interval=0.05, observe=OBSERVE)
    plain = simulate(oscillator(fmus), JacobiConfig(1e-3), experiment)
    observed = simulate(oscillator(fmus), JacobiConfig(1e-3), experiment, observers=(Counter(), Counter()))
    for name in OBSERVE:
        np.testing.assert_array_equal(plain[name], observed[name])
    assert plain.bonds == observed.bonds


def test_an_observer_stops_the_run_with_a_divergence_that_carries_the_partial_result(fmus):
    class StopAt(Observer):
        def stepped(self, run: Run, h_ns: int) -> None:
            if run.time >= 0.05 - 1e-12:
                raise run.diverged("enough", h_ns)

    with pytest.raises(DivergenceError, match=r"^jacobi co-simulation diverged at t = 0.05 s, macro step 10 ms: "
                                              r"enough$") as caught:
        simulate(oscillator(fmus), JacobiConfig(1e-2), Experiment(stop_time=1.0, output_interval=1e-2,
                                                                   observe=OBSERVE), observers=(StopAt(),))
    np.testing.assert_allclose(caught.value.partial.time, [0.0, 0.01, 0.02, 0.03, 0.04, 0.05], atol=1e-12)


def test_the_experiments_own_watch_runs_before_the_observers_and_progress_after(fmus):
    order = []

    class Mark(Observer):
        def stepped(self, run: Run, h_ns: int) -> None:
            order.append("observer")

    def monitor(t, values, bonds):
        order.append("monitor")

    simulate(oscillator(fmus), JacobiConfig(1e-2), Experiment(stop_time=0.02, observe=OBSERVE, monitor=monitor),
             progress=lambda t, stop: order.append("progress"), observers=(Mark(),))
    assert order == ["monitor", "observer"] + ["monitor", "observer", "progress"] * 2


def test_anything_but_an_observer_is_refused(fmus):
    with pytest.raises(TypeError, match="observers must be cosim.Observer instances, got \\['function'\\]"):
        simulate(oscillator(fmus), JacobiConfig(1e-2), Experiment(stop_time=0.02), observers=(lambda: None,))
