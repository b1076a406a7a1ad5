"""Case 1 statics: equilibrium, the Table I targets, mesh convergence, calibration and bad input."""
import numpy as np
import pytest

from softroll.softlayer import (ContactParameters, LayerModel, LayerParameters, calibrate_width, fit_exponent,
                       solve_static, table1_deformations)
from softroll.softlayer.paper_data import TABLE1_DEFORMATION_MM, TABLE1_FORCE_N

R = 0.05
CONTACT = ContactParameters()


@pytest.fixture(scope="module")
def table1():
    return table1_deformations(LayerParameters(), CONTACT, R)


def test_equilibrium_and_symmetry(table1):
    model = LayerModel()
    for weight, sol in zip(TABLE1_FORCE_N[1:], table1):
        assert sol.wrench[1] == pytest.approx(weight, rel=1e-9)               # the layer carries the weight
        assert abs(sol.wrench[0]) < 1e-8 * weight and abs(sol.wrench[2]) < 1e-8 * weight * R  # symmetric
        assert sol.residual < 1e-10                                          # K u = f on the free DOFs
        assert np.sum(sol.normal) == pytest.approx(weight, rel=0.05)          # mostly normal, some friction
        uy = sol.u[model.top_dofs[:, 1]]
        assert np.argmin(uy) == np.argmin(np.abs(model.top_positions[:, 0] - 0.125))  # deepest at the centre


def test_table1_targets(table1):
    paper = TABLE1_DEFORMATION_MM[1:]
    model_mm = np.array([s.max_deformation for s in table1]) * 1e3
    rel = model_mm / paper - 1
    assert np.max(np.abs(rel)) <= 0.08
    assert np.sqrt(np.mean(rel**2)) <= 0.04
    assert 1.4 <= fit_exponent(TABLE1_FORCE_N[1:], model_mm) <= 1.6


def test_penalty_penetration_is_small(table1):
    heaviest = table1[-1]
    assert heaviest.sinkage - heaviest.max_deformation < 0.05 * heaviest.max_deformation


def test_deformation_grows_with_weight(table1):
    deformation = [s.max_deformation for s in table1]
    nodes = [s.contact_nodes for s in table1]
    assert np.all(np.diff(deformation) > 0) and np.all(np.diff(nodes) >= 0)


def test_thin_layer_limit():
    """A thin Winkler layer of modulus E / ((1 - nu^2) H) under a cylinder: F = (4 sqrt 2 / 3) k b sqrt(R) d^1.5.
    With nu = 0 the foundation idealisation is closest; the FE layer shears, so agree to 10 %."""
    layer = LayerParameters(poisson_ratio=0.0, nx=400)
    sol = solve_static(LayerModel(layer), CONTACT, R, 0.125, 49.05)
    k = layer.youngs_modulus / layer.thickness
    winkler = (49.05 / (4 * np.sqrt(2) / 3 * k * layer.width * np.sqrt(R))) ** (2 / 3)
    assert sol.max_deformation == pytest.approx(winkler, rel=0.10)


@pytest.mark.parametrize("weight", [49.05, 98.1])
def test_mesh_convergence(weight):
    deformation, sinkage = [], []
    for nx in (100, 200, 400):
        sol = solve_static(LayerModel(LayerParameters(nx=nx)), CONTACT, R, 0.125, weight)
        deformation.append(sol.max_deformation)
        sinkage.append(sol.sinkage)
    for values in (deformation, sinkage):
        d1, d2 = abs(values[1] - values[0]), abs(values[2] - values[1])
        assert d2 < d1 < 0.03 * values[2]


@pytest.mark.slow
def test_calibration_recovers_default_width_and_thin_layer_scaling():
    fit = calibrate_width(R)
    assert fit.width == pytest.approx(LayerParameters().width, rel=2e-3)
    assert fit.rms_rel_err <= 0.04
    wider = calibrate_width(0.1)
    # only b sqrt(R) matters for a thin layer
    assert wider.width_sqrt_radius == pytest.approx(fit.width_sqrt_radius, rel=0.03)


@pytest.mark.parametrize("kwargs, message", [
    (dict(youngs_modulus=0.0), "youngs_modulus must be > 0 Pa"),
    (dict(poisson_ratio=0.5), "poisson_ratio must be > -1 and < 0.5"),
    (dict(poisson_ratio=-1.0), "poisson_ratio must be > -1 and < 0.5"),
    (dict(nx=0), "nx must be an integer >= 1"),
    (dict(ny=0), "ny must be an integer >= 1"),
    (dict(thickness=-1.0), "thickness must be > 0 m"),
    (dict(density=float("nan")), "density must be > 0 kg/m3"),
])
def test_layer_parameter_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LayerParameters(**kwargs)


@pytest.mark.parametrize("args, message", [
    (dict(radius=0.0), "radius must be > 0 m"),
    (dict(weight=-1.0), "weight must be >= 0 N"),
    (dict(x=0.3), "x must be >= 0 and <= 0.25 m"),
    (dict(x=-0.01), "x must be >= 0 and <= 0.25 m"),
])
def test_static_input_errors(args, message):
    call = dict(radius=R, x=0.125, weight=10.0)
    call.update(args)
    with pytest.raises(ValueError, match=message):
        solve_static(LayerModel(LayerParameters(nx=20)), CONTACT, call["radius"], call["x"], call["weight"])


@pytest.mark.parametrize("nx, x", [(1, 0.125), (2, 0.075)])
def test_a_mesh_with_no_node_under_the_disc_is_refused_naming_nx(nx, x):
    """Elements of at least the disc's diameter can leave no node under it: refused, with the bound on nx (the
    0.25 m layer and R = 0.05 m: nx > 2.5), not a numpy error."""
    with pytest.raises(ValueError, match=rf"mesh is too coarse for the disc: .*nx > 2\.5 \(got nx = {nx}\)"):
        solve_static(LayerModel(LayerParameters(nx=nx)), CONTACT, R, x, 10.0)


def test_zero_weight_leaves_the_layer_undeformed():
    sol = solve_static(LayerModel(LayerParameters(nx=20)), CONTACT, R, 0.125, 0.0)
    assert sol.max_deformation == 0.0 and sol.contact_nodes == 0
