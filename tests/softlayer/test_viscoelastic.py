"""The Prony-series solid (``softlayer.viscoelastic``) against its closed forms.

* A single plane-stress Q4 element of the layer's own stiffness (``softlayer.fields``, unit modulus), its
  nodes moved to a uniform uniaxial strain and held: the reaction over the edge's area follows the ramp's
  exact response to round-off (strain ramped over 1 ms, steps of 0.1 ms), and, the strain applied in one
  step of 10 us, relaxes as the ideal step's closed form E(t) eps to 0.5 %.
* A material point under harmonic strain: the loss tangent from the steady cycles' stress matches
  tan delta(omega) = E'' / E' to 2e-4 (the issue's target: 1 %), over three decades around the relaxation
  times.
* Limits: no terms (or tau -> 0) gives the elastic solid; a very long tau gives E_inf + E_1.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from softroll.schema import ParameterValueError
from softroll.softlayer.fields import stiffness_matrix
from softroll.softlayer.mesh import QuadMesh
from softroll.softlayer.viscoelastic import BranchState, PronySeries

SERIES = PronySeries(e_inf=1.0e6, e_1=1.5e6, tau_1=0.02, e_2=0.6e6, tau_2=0.2)
NU, WIDTH = 0.48, 0.03


def _element_reaction(series: PronySeries, ramp: float, dt: float, t_end: float, strain: float = 1e-3):
    """(times [s], sigma_xx [Pa]): one Q4 element (5 x 5 mm) stretched along x to ``strain`` over ``ramp``
    [s] with the lateral contraction of uniaxial stress, its branches carried as nodal displacement fields;
    steps of ``dt`` after a first step of ``min(ramp, dt)``."""
    mesh = QuadMesh(0.005, 0.005, 1, 1)
    k1 = stiffness_matrix(mesh, 1.0, NU, WIDTH).toarray()         # all four nodes: no support here
    x, y = mesh.nodes[:, 0], mesh.nodes[:, 1]
    shape = np.column_stack([x, -NU * y]).ravel()                  # u for unit strain: eps_x = 1, sigma_y = 0
    right = np.flatnonzero(np.isclose(x, x.max()))
    state = BranchState(series, np.zeros_like(shape))
    times, stress = [0.0], [0.0]
    first = min(ramp, dt)
    for k in range(int(round((t_end - first) / dt)) + 1):
        t = first + k * dt
        state.advance(strain * min(t / ramp, 1.0) * shape, t - times[-1])
        force = k1 @ state.effective()
        times.append(t)
        stress.append(force[2 * right].sum() / (0.005 * WIDTH))
    return np.array(times), np.array(stress)


def _ramp_response(series: PronySeries, ramp: float, t: np.ndarray, strain: float) -> np.ndarray:
    """sigma(t) of the series for eps = strain * min(t / ramp, 1), exactly (convolution of the ramp)."""
    moduli, times = series.terms
    rate = strain / ramp
    inside = np.minimum(t, ramp)[:, None]
    after = np.maximum(t - ramp, 0.0)[:, None]
    branches = rate * times * (1 - np.exp(-inside / times)) * np.exp(-after / times)
    return series.e_inf * strain * np.minimum(t / ramp, 1.0) + branches @ moduli


def test_a_single_element_follows_the_series_exactly_for_a_strain_linear_in_each_step():
    strain, ramp = 1e-3, 1e-3
    t, sigma = _element_reaction(SERIES, ramp, 1e-4, 1.0, strain)
    np.testing.assert_allclose(sigma, _ramp_response(SERIES, ramp, t, strain), rtol=1e-9, atol=1e-6)


def test_a_single_element_under_a_step_of_strain_relaxes_as_the_series_closed_form():
    strain = 1e-3
    r = 1e-5                                                        # the step applied in 10 us
    t, sigma = _element_reaction(SERIES, r, 1e-4, 1.0, strain)
    ideal = SERIES.relaxation_modulus(t[1:]) * strain
    # a ramp over r answers as the step delayed by r / 2, off by at most r / 2 max|E'(t) / E(t)|: 1.3e-4
    moduli, times = SERIES.terms
    bound = r / 2 * np.sum(moduli / times) / SERIES.instantaneous_modulus
    assert np.max(np.abs(sigma[1:] / ideal - 1)) <= 1.05 * bound <= 5e-3       # the target: 0.5 %
    assert sigma[1] > 2.9 * sigma[-1]                                # it relaxed: E(0) / E(1 s) = 3.1


@pytest.mark.parametrize("omega", [0.5, 5.0, 50.0, 500.0])      # rad/s: tau_1 omega from 0.01 to 10
def test_under_harmonic_strain_the_loss_tangent_is_the_series_one(omega):
    period = 2 * math.pi / omega
    steps = 400                                                    # per period
    dt = period / steps
    cycles = int(np.ceil(10 * max(SERIES.terms[1]) / period)) + 3   # transients gone: 10 tau_2
    state = BranchState(SERIES, np.zeros(1))
    t = np.arange(1, cycles * steps + 1) * dt
    sigma = np.empty(len(t))
    for k, tk in enumerate(t):
        state.advance(np.array([math.sin(omega * tk)]), dt)
        sigma[k] = state.effective()[0]
    last = slice(len(t) - 2 * steps, len(t))                        # the last two cycles
    basis = np.column_stack([np.sin(omega * t[last]), np.cos(omega * t[last])])
    storage, loss = np.linalg.lstsq(basis, sigma[last], rcond=None)[0]
    # the strain is linear between steps, a chord of the sine: off by about (omega dt)^2 / 12 = 2e-5, and the
    # start's transient decays by exp(-10) before the last cycles (the target is 1 %)
    assert loss / storage == pytest.approx(float(SERIES.loss_tangent(omega)), rel=2e-4)
    assert storage == pytest.approx(float(SERIES.complex_modulus(omega).real), rel=2e-4)


def test_the_elastic_solid_comes_back_without_terms_and_for_short_or_long_relaxation():
    t = np.linspace(0.0, 0.5, 6)
    assert np.all(PronySeries(e_inf=1.7e6).relaxation_modulus(t) == 1.7e6)
    fast = PronySeries(e_inf=1.7e6, e_1=1e6, tau_1=1e-9)
    slow = PronySeries(e_inf=1.7e6, e_1=1e6, tau_1=1e9)
    for series, modulus in ((fast, 1.7e6), (slow, 2.7e6)):
        _, sigma = _element_reaction(series, 1e-3, 1e-4, 0.05)
        assert sigma[-1] == pytest.approx(modulus * 1e-3, rel=1e-6)


@pytest.mark.parametrize("field, value, message", [
    ("e_inf", 0.0, "e_inf must be > 0 Pa"),
    ("e_2", -1.0, "e_2 must be >= 0 Pa"),
    ("tau_3", 0.0, "tau_3 must be > 0 s"),
])
def test_bad_series_parameters_are_refused_with_their_range(field, value, message):
    with pytest.raises(ParameterValueError, match=message):
        PronySeries(**{field: value})


def test_a_step_must_be_positive():
    with pytest.raises(ValueError, match="dt must be > 0 s"):
        SERIES.step_coefficients(0.0)
