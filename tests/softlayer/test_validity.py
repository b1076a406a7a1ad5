"""The layer model's range of validity (softlayer.validity): one set of limits for the statics, the stepper,
the reference and the co-simulation's watch."""
import math

import pytest

import softroll.softlayer.dynamics as dynamics
from softroll.softlayer import LayerParameters
from softroll.softlayer.validity import (FLY_OFF_CLEARANCE, MAX_INDENTATION, ExcessiveIndentationError, ModelRangeError,
                                check_indentation, check_sinkage, fly_off_message, over_layer, pose_cause)

LAYER = LayerParameters()
R, H = 0.05, LAYER.thickness


def test_the_dynamics_module_re_exports_the_same_limit_and_error():
    assert dynamics.MAX_INDENTATION is MAX_INDENTATION == 0.25
    assert dynamics.ExcessiveIndentationError is ExcessiveIndentationError and dynamics.check_indentation is check_indentation
    assert issubclass(ExcessiveIndentationError, ModelRangeError) and issubclass(ModelRangeError, ValueError)


def test_check_indentation_message_and_load():
    assert check_indentation(LAYER, R, (0.1, H + R - 1e-3, 0.0)) == pytest.approx(1e-3)
    with pytest.raises(ExcessiveIndentationError, match=r"^disc pose x = 0 m, y = 0 m indents the layer surface by 55 mm, "
                                               r"beyond 25% of its 5 mm thickness \(1.25 mm\), the range of the "
                                               r"small-strain model$"):
        check_indentation(LAYER, R, (0.0, 0.0, 0.0))
    with pytest.raises(ExcessiveIndentationError, match=r"^at t = 1 s, a weight of 500 N: disc pose"):
        check_indentation(LAYER, R, (0.1, H + R - 2e-3, 0.0), load="at t = 1 s, a weight of 500 N")
    with pytest.raises(ExcessiveIndentationError):
        check_indentation(LAYER, R, (0.1, math.nan, 0.0))


def test_check_sinkage_names_the_load_and_estimates_the_largest_within_range():
    check_sinkage(LAYER, MAX_INDENTATION * H, 280.0)                     # at the limit: accepted
    with pytest.raises(ExcessiveIndentationError, match=r"^a load of 400 N sinks the disc 1.5 mm into the layer already at "
                                               r"300 N of it, .* about 228 N$"):
        check_sinkage(LAYER, 1.5e-3, 400.0, reached=300.0)


def test_over_the_layer_and_flown_off():
    assert over_layer(LAYER, 0.0) and over_layer(LAYER, LAYER.length) and not over_layer(LAYER, -1e-9)
    assert fly_off_message(LAYER, R, (0.1, H + R + FLY_OFF_CLEARANCE * H, 0.0)) is None
    assert fly_off_message(LAYER, R, (0.1, H + R + 0.632, 0.0)).startswith(
        "the disc flew off the layer: its lowest point is 632 mm above the undeformed surface")
    assert pose_cause(LAYER, R, (0.1, H + R - 4e-4, 0.0)) is None
    assert pose_cause(LAYER, R, (-0.01, H + R, 0.0)).startswith("the disc left the layer past its end at x = 0:")
    assert pose_cause(LAYER, R, (0.1, math.inf, 0.0)) == "the disc's pose is not finite: y = inf"
