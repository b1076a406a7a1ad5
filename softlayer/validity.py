"""The range of validity of the layer model, in one place: the static solver, the SoftLayer stepper (inside
the FMU), the monolithic reference and the co-simulation's physics watch (``softroll.run_cosim``) all check
a disc against the same limits.

* **Indentation** (the small-strain limit): the disc may indent the undeformed surface by at most
  ``MAX_INDENTATION`` of the layer's thickness H. The layer is linear (small strain); Table I's largest load,
  98.1 N, indents 12 % of it (0.6 mm of 5 mm). Beyond the limit the layer refuses the pose
  (:class:`ExcessiveIndentationError`), and a static solve names the load that sank the disc that far. The
  indentation is that of the disc's lowest point over the layer, so it counts the layer's deformation and
  the penalty springs' penetration together.
* **Over the layer**: the disc centre's x within [0, length]. A disc beyond an end is outside the scenario:
  the layer model has no ground beyond its ends. The stepper and the reference state it once per run, as a
  :class:`LayerEdgeWarning`; the static solver refuses such an x.
* **Fly-off**: a disc whose lowest point is more than ``FLY_OFF_CLEARANCE`` layer thicknesses above the
  undeformed surface has left it (it cannot bounce that high in a rolling scenario).

Every check raises or warns with a one-line message naming the disc's pose (and the load, where one is given).
"""
from __future__ import annotations

import math
from typing import Callable

from .parameters import LayerParameters

__all__ = ["FLY_OFF_CLEARANCE", "MAX_INDENTATION", "ExcessiveIndentationError", "LayerEdgeWarning",
           "ModelRangeError", "check_indentation", "check_sinkage", "clearance", "fly_off_message", "indentation",
           "off_layer_message", "over_layer", "pose_cause"]

#: deepest indentation of the undeformed surface by the disc that the layer accepts, as a fraction of its
#: thickness. The model is linear (small strain); Table I's largest load, 98.1 N, indents 12 % of it.
MAX_INDENTATION = 0.25
#: height of the disc's lowest point above the undeformed surface, in layer thicknesses, beyond which the disc
#: has flown off the layer
FLY_OFF_CLEARANCE = 1.0


class ModelRangeError(ValueError):
    """A state beyond the range of validity of the layer model: a modelling error, not a solver failure."""


class ExcessiveIndentationError(ModelRangeError):
    """The disc pose indents the layer beyond the range of the small-strain model: a modelling error."""



class LayerEdgeWarning(UserWarning):
    """The disc centre has left the layer's x range [0, length]: the results beyond are outside the model."""


def indentation(layer: LayerParameters, radius: float, pose) -> float:
    """Indentation [m] of the undeformed surface by a disc of ``radius`` [m] at ``pose`` (x, y, ...): the depth
    of the disc's lowest point over the layer below the surface, (H + R) - y for a disc over the layer; past
    an end, that of the rim point above the end; -inf where the disc is entirely beyond the layer."""
    x, y = float(pose[0]), float(pose[1])
    beyond = max(0.0 - x, x - layer.length, 0.0)
    if beyond >= radius:
        return -math.inf
    reach = radius if beyond == 0.0 else math.sqrt(radius * radius - beyond * beyond)
    return layer.thickness + reach - y


def _limit(layer: LayerParameters) -> float:
    return MAX_INDENTATION * layer.thickness


def _range_text(layer: LayerParameters) -> str:
    return (f"beyond {MAX_INDENTATION:.0%} of its {layer.thickness * 1e3:g} mm thickness "
            f"({_limit(layer) * 1e3:.4g} mm), the range of the small-strain model")


def check_indentation(layer: LayerParameters, radius: float, pose,
                      load: str | Callable[[], str] | None = None) -> float:
    """Indentation [m] (:func:`indentation`) of the layer by a disc of ``radius`` [m] at ``pose``; raises
    ExcessiveIndentationError beyond MAX_INDENTATION of the thickness H. ``load`` (e.g. ``"a weight of
    98.1 N"``, or a function returning it, called only then) is named in the message where given."""
    depth = indentation(layer, radius, pose)
    if not depth <= _limit(layer):            # NaN counts as beyond
        load = load() if callable(load) else load
        by = f"{load}: " if load else ""
        raise ExcessiveIndentationError(
            f"{by}disc pose x = {float(pose[0]):.6g} m, y = {float(pose[1]):.6g} m indents the layer surface by "
            f"{depth * 1e3:.4g} mm, {_range_text(layer)}")
    return depth


def check_sinkage(layer: LayerParameters, sinkage: float, load: float, reached: float | None = None) -> None:
    """Static check: the disc's sinkage (H + R) - y [m] under a vertical ``load`` [N]; raises
    ExcessiveIndentationError (a ModelRangeError) naming the load beyond MAX_INDENTATION of the thickness.
    ``reached`` [N] is the part of the load at which the sinkage was found, where the load is applied in
    increments."""
    if not sinkage <= _limit(layer):
        at = f" already at {reached:.4g} N of it" if reached is not None and reached < load else ""
        raise ExcessiveIndentationError(
            f"a load of {load:.6g} N sinks the disc {sinkage * 1e3:.4g} mm into the layer{at}, {_range_text(layer)}; "
            f"the largest load within that range is about {_largest_load(layer, sinkage, reached or load):.3g} N")


def _largest_load(layer: LayerParameters, sinkage: float, load: float) -> float:
    """Load [N] at the sinkage limit, from a thin-layer (Winkler) cylinder: load ~ sinkage^(3/2)."""
    return load * (_limit(layer) / sinkage) ** 1.5


def over_layer(layer: LayerParameters, x: float) -> bool:
    """Whether the disc centre's x [m] lies over the layer, within [0, length]."""
    return 0.0 <= float(x) <= layer.length


def off_layer_message(layer: LayerParameters, pose, t: float | None = None) -> str:
    """The one-line statement that the disc at ``pose`` has left the layer's x range (at time ``t`` [s])."""
    when = f"at t = {t:.6g} s " if t is not None else ""
    x = float(pose[0])
    end = "x = 0" if x < 0 else f"x = {layer.length:g} m"
    return (f"the disc left the layer {when}past its end at {end}: its centre is at x = {x:.6g} m, outside "
            f"[0, {layer.length:g}] m; the layer model has no support beyond its ends")


def clearance(layer: LayerParameters, radius: float, pose) -> float:
    """Height [m] of the disc's lowest point above the undeformed surface, y - (H + R) (negative: sunk in)."""
    return float(pose[1]) - (layer.thickness + radius)


def fly_off_message(layer: LayerParameters, radius: float, pose) -> str | None:
    """The one-line statement that the disc at ``pose`` has flown off the layer (its lowest point more than
    FLY_OFF_CLEARANCE thicknesses above the undeformed surface), or None."""
    gap = clearance(layer, radius, pose)
    limit = FLY_OFF_CLEARANCE * layer.thickness
    if gap <= limit:                              # NaN is not handled here: the callers check finiteness
        return None
    return (f"the disc flew off the layer: its lowest point is {gap * 1e3:.4g} mm above the undeformed surface "
            f"(x = {float(pose[0]):.6g} m, y = {float(pose[1]):.6g} m), more than {limit * 1e3:.4g} mm "
            f"({FLY_OFF_CLEARANCE:g} layer thickness)")


def pose_cause(layer: LayerParameters, radius: float, pose) -> str | None:
    """Why a disc pose (x [m], y [m], theta [rad]) lies outside what the layer model covers, in one line: not
    finite, off the layer's x range, or flown off it; None for a pose it covers. (The indentation is the
    layer's own check: :func:`check_indentation`.)"""
    bad = [f"{name} = {float(v)!r}" for name, v in zip(("x", "y", "theta"), pose) if not math.isfinite(float(v))]
    if bad:
        return f"the disc's pose is not finite: {', '.join(bad)}"
    if not over_layer(layer, pose[0]):
        return off_layer_message(layer, pose)
    return fly_off_message(layer, radius, pose)
