"""The monolithic reference: layer, disc, controller and contact in one implicit BDF2 scheme.

The layer's free DOFs, the disc pose (x, y, theta) and the contact interface are advanced together: the
disc equations m q'' = wrench + weight + F_c join the contact Newton solve of ``softlayer`` as three more
unknowns, with the same BDF2 coefficients as the layer. The physics code is the same as in the FMUs
(``softlayer``, ``disc``, ``controller``); only the coupling differs. It sits in the application, beside
the co-simulation it checks, because it is the one place that couples the three physics packages
directly, as the master couples their FMUs.

The layer's range of validity (``softlayer.validity``) is checked at every step, as in the SoftLayer FMU: a
disc that indents the layer beyond the small-strain range stops the run (``ExcessiveIndentationError``, naming the
time and the load on the disc), and a disc centre that leaves the layer's x range is stated once, as a
``LayerEdgeWarning``.
"""
from __future__ import annotations

import warnings

import numpy as np

from softroll.controller import TrajectoryController, pd_force
from softroll.disc import DiscParameters, kinetic_energy, momenta
from softroll.softlayer import ContactParameters, LayerModel, LayerParameters
from softroll.softlayer.dynamics import LayerIntegrator
from softroll.softlayer.interface import DiscLaw, DiscUnknowns
from softroll.softlayer.parameters import check_range
from softroll.softlayer.validity import LayerEdgeWarning, check_indentation, off_layer_message, over_layer

from .results import EnergyAccount
from .series import RECORDED

__all__ = ["MonolithicReference"]

_ZERO3, _EYE3 = np.zeros(3), np.eye(3)
_ZERO3.flags.writeable = _EYE3.flags.writeable = False


class MonolithicReference:
    """The whole system of the paper in one state vector.

    Parameters
    ----------
    layer, contact : layer and interface parameters; disc : DiscParameters (mass [kg], radius [m]);
    controller : TrajectoryController or None (None: no actuator force, as in Case 1)
    """

    def __init__(self, layer: LayerParameters, contact: ContactParameters, disc: DiscParameters,
                 controller: TrajectoryController | None = None):
        self.disc = disc
        self.controller = controller
        self.model = LayerModel(layer)
        self.layer = LayerIntegrator(self.model, contact, disc.radius)
        self.mass_matrix = np.diag([disc.mass, disc.mass, disc.inertia])
        self.t = 0.0
        self.q = np.zeros(3)
        self.qd = np.zeros(3)
        self.q_prev, self.qd_prev = self.q.copy(), self.qd.copy()
        self.work = {"controller": 0.0, "gravity": 0.0}
        self.wrench = np.zeros(3)
        self.actuator_force = 0.0
        self.left_layer: str | None = None         # the statement that the disc left the layer, once

    # -- initial states ------------------------------------------------------------------------------
    def start_at_equilibrium(self, x: float) -> None:
        """Disc in static equilibrium at x [m] (Case 2): layer, contact springs and disc consistent."""
        sol = self.layer.start_at_equilibrium(x, self.disc.weight)
        self._start(sol.pose, sol.wrench)

    def start_touching(self, x: float) -> None:
        """Disc at rest just touching the undeformed layer at x [m] (Case 1 release)."""
        check_range("x", x, "m", ge=0, le=self.model.params.length)
        self.layer.reset()
        self._start(np.array([x, self.model.params.thickness + self.disc.radius, 0.0]), np.zeros(3))

    def _start(self, pose, wrench) -> None:
        self.t = 0.0
        self.q, self.qd = np.array(pose, float), np.zeros(3)
        self.q_prev, self.qd_prev = self.q.copy(), self.qd.copy()
        self.y0 = self.q[1]
        self.wrench = np.array(wrench, float)
        self.work = {"controller": 0.0, "gravity": 0.0}
        self._stored0 = self.layer.elastic_energy + self.layer.spring_energy
        self.actuator_force = self._actuator_force(self.t, self.q[0], 0.0)
        self._x_d = self._reference_motion(self.t)[0]       # the desired position now [m] (record)

    def _actuator_force(self, t: float, x: float, v: float) -> float:
        """F_c [N] of the PD controller (controller package) at t [s], x [m], v [m/s]; 0 without one."""
        return 0.0 if self.controller is None else self.controller(t, x, v).force

    def _reference_motion(self, t):
        """(x_d [m], v_d [m/s], K39 [N/m], R40 [N s/m]) at time t [s]; zero gains without a controller."""
        if self.controller is None:
            return 0.0, 0.0, 0.0, 0.0
        traj, gains = self.controller.trajectory, self.controller.gains
        return float(traj.position(t)), float(traj.velocity(t)), gains.kp, gains.kd

    # -- one step ------------------------------------------------------------------------------------
    def step(self, h: float) -> None:
        """Advance the whole system by h [s]."""
        co = self.layer.coefficients(h)
        bq = co.offset(self.q, self.q_prev)
        bqd = co.offset(self.qd, self.qd_prev)
        t_new = self.t + h
        mass = self.mass_matrix
        x_d, v_d, kp, kd = self._reference_motion(t_new)
        # z = the pose at the step end; its twist is gain z + bq and its acceleration gain^2 z + gain bq + bqd
        # (BDF2). The disc equations m q'' = W + g + F_c e_x, with the PD force of eq. (17) (the same law as
        # controller.pd) F_c = kp (x_d - z_x) + kd (v_d - gain z_x - bq_x), are linear in z and W:
        A = co.gain**2 * mass
        A[0, 0] += kp + kd * co.gain
        b = mass @ (co.gain * bq + bqd)
        b[0] -= kp * x_d + kd * (v_d - bq[0])
        b[1] += self.disc.weight
        disc = DiscUnknowns(pose0=_ZERO3, twist0=bq, P=_EYE3, T=co.gain * _EYE3, law=DiscLaw(A, b, -_EYE3),
                            z0=self.q + h * self.qd)
        sol = self.layer.advance(h, disc, self.q)
        q_new = sol.z
        qd_new = co.gain * q_new + bq
        force = 0.0 if self.controller is None else pd_force(self.controller.gains, x_d, v_d, q_new[0], qd_new[0]).force
        # Simpson's rule for the controller's work, with the mid-step velocity and force
        v_mid = (q_new[0] - self.q[0]) / h
        f_mid = self._actuator_force(self.t + 0.5 * h, 0.5 * (q_new[0] + self.q[0]), v_mid)
        self.work["controller"] += h / 6.0 * (self.actuator_force * self.qd[0] + 4.0 * f_mid * v_mid
                                              + force * qd_new[0])
        self.work["gravity"] = -self.disc.weight * (q_new[1] - self.y0)
        self.q_prev, self.qd_prev, self.q, self.qd, self.t = self.q, self.qd, q_new, qd_new, t_new
        self.wrench = sol.contact.wrench.copy()
        self.actuator_force, self._x_d = force, x_d
        self._check_validity()

    def _check_validity(self) -> None:
        """The layer's range of validity at the new pose: ExcessiveIndentationError beyond the small-strain range (the
        message names the time and the loads on the disc); a LayerEdgeWarning, once, off the layer's ends."""
        params = self.model.params

        def load() -> str:
            controller = "" if self.controller is None else f", actuator force {self.actuator_force:.4g} N"
            return f"at t = {self.t:.6g} s, the disc of weight {self.disc.weight:.6g} N{controller}"

        check_indentation(params, self.disc.radius, self.q, load=load)
        if self.left_layer is None and not over_layer(params, self.q[0]):
            self.left_layer = off_layer_message(params, self.q, self.t)
            warnings.warn(self.left_layer, LayerEdgeWarning, stacklevel=3)

    # -- records -------------------------------------------------------------------------------------
    def record(self) -> dict[str, float]:
        """The recorded columns of :mod:`softroll.series` now (SI units)."""
        p = momenta(self.disc, self.qd)
        x_d = np.nan if self.controller is None else self._x_d
        lay = self.layer
        values = (self.t, *self.q, *self.qd, *p, self.actuator_force, x_d, lay.contact_node_count, lay.contact_width,
                  lay.max_deformation, *self.wrench, lay.dissipated_energy)
        return dict(zip(RECORDED, values))

    def energy(self) -> EnergyAccount:
        """Energy account since the start [J]: the work of the controller and of gravity equals the change in
        kinetic energy (disc and layer) plus the change in stored energy (layer strain and penalty springs)
        plus what was dissipated (material, contact dampers, friction); the residual is what is left."""
        lay = self.layer
        kinetic = kinetic_energy(self.disc, self.qd) + lay.kinetic_energy
        stored = lay.elastic_energy + lay.spring_energy - self._stored0
        work = self.work["controller"] + self.work["gravity"]
        dissipated = lay.dissipated_energy
        residual = work - kinetic - stored - dissipated
        return EnergyAccount(input_work_J=work, controller_work_J=self.work["controller"],
                             gravity_work_J=self.work["gravity"], kinetic_J=kinetic, elastic_J=stored,
                             dissipated_J=dissipated, residual_J=residual,
                             residual_rel=residual / abs(work) if work else 0.0,
                             dissipated_by={f"{k}_J": v for k, v in lay.dissipated.items()})
