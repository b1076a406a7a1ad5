"""The layer stepper's undo snapshot (what the SoftLayer FMU takes before every step to roll a failed one back):
a step never changes a snapshot's arrays in place, and a restored stepper repeats the step bit for bit."""
import numpy as np

from softroll.softlayer.dynamics import _STATE_KEYS, LayerStepper
from softroll.scenarios import RollConfig


def _rolling(stepper, pose, steps, start=0):
    """Steps of Case 2's rolling motion from the equilibrium pose; the wrench of each [N, N, N m]."""
    out = []
    for i in range(start, start + steps):
        out.append(stepper.step(1.25e-3, pose + [2e-5 * i, 0.0, -4e-4 * i], [0.016, 0.0, -0.32]))
    return np.array(out)


def _frozen(snapshot):
    """Deep copies of every array in a snapshot, to compare the snapshot with later."""
    (values, dissipated, observed), wrench, end_pose, pending, last_dt = snapshot
    arrays = [np.array(v, copy=True) if isinstance(v, np.ndarray) else v for v in values]
    state = values[_STATE_KEYS.index("state")]
    return arrays, state.copy(), dict(dissipated), wrench.copy(), None if end_pose is None else end_pose.copy(), \
        pending.copy(), last_dt, observed


def test_a_step_changes_no_array_of_a_snapshot_and_restore_repeats_it_exactly():
    config = RollConfig()
    stepper = LayerStepper(config.layer, config.contact, config.disc.radius, config.step)
    pose = stepper.set_equilibrium(config.x0, config.disc.weight)
    _rolling(stepper, pose, 40)                               # into the rolling, with contact history
    snapshot = stepper.snapshot()
    before = _frozen(snapshot)
    first = _rolling(stepper, pose, 25, start=40)
    after = _frozen(snapshot)
    for a, b in zip(before[0], after[0]):                     # the integrator's arrays and numbers
        assert a is b or np.array_equal(a, b)
    for a, b in zip((before[1].active, before[1].sliding, before[1].elongation),
                    (after[1].active, after[1].sliding, after[1].elongation)):
        np.testing.assert_array_equal(a, b)
    assert before[2] == after[2] and before[6:] == after[6:]
    for a, b in zip(before[3:6], after[3:6]):
        np.testing.assert_array_equal(a, b)
    end = stepper.get_state()
    stepper.restore(snapshot)
    again = _rolling(stepper, pose, 25, start=40)
    np.testing.assert_array_equal(again, first)
    repeat = stepper.get_state()
    for key in ("u", "v", "normal", "tangential"):
        np.testing.assert_array_equal(repeat["integrator"][key], end["integrator"][key])
    assert repeat["integrator"]["dissipated"] == end["integrator"]["dissipated"]


def test_the_contact_observables_kept_at_each_step_equal_those_of_the_whole_surface():
    """contact_node_count, contact_width, max_deformation and elastic_energy as each step leaves them (the
    compiled kernel's, from its candidates) against their computation over the whole layer."""
    from softroll.softlayer.statics import contact_width
    config = RollConfig()
    stepper = LayerStepper(config.layer, config.contact, config.disc.radius, config.step)
    pose = stepper.set_equilibrium(config.x0, config.disc.weight)
    layer, model = stepper.integrator, stepper.model
    k = model.stiffness
    # both sum the u_i K_ij u_j in their own order, each within (n + a row's entries) u |u|^T |K| |u| / 2 (u = eps / 2)
    roundings = k.shape[0] + np.diff(k.indptr).max()
    for i in range(60):
        stepper.step(1.25e-3, pose + [2e-5 * i, 0.0, -4e-4 * i], [0.016, 0.0, -0.32])
        x = model.top_positions[:, 0] + layer.u[model.top_dofs[:, 0]]
        assert layer.contact_node_count == np.count_nonzero(layer.normal > 0) > 0
        assert layer.contact_width == contact_width(x, layer.normal > 0) > 0
        magnitude = 0.5 * float(np.abs(layer.u) @ (abs(k) @ np.abs(layer.u)))
        assert abs(layer.elastic_energy - model.elastic_energy(layer.u)) <= roundings * np.finfo(float).eps * magnitude
        assert layer.max_deformation == max(-layer.u[model.top_dofs[:, 1]].min(), 0.0) > 0
