"""The jacobi master reproduces libcosim's fixed-step algorithm (libcosimpy) on the same FMUs, to round-off."""
import numpy as np
import pytest

from softroll.cosim import Experiment, JacobiConfig, read_osp, simulate
from fmus.oscillators import TWO, two_body, two_body_exact

libcosim = pytest.importorskip("libcosimpy")
from libcosimpy.CosimEnums import CosimVariableType  # noqa: E402
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

STEP_NS = 2_000_000  # 2 ms
N_STEPS = 400
OBSERVED = ("mass1.x", "mass1.v", "mass2.x", "mass2.v", "spring.F_a", "spring.s")


def run_libcosim(execution: CosimExecution, index: dict[str, int]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Step ``execution`` N_STEPS times; (times [ns], values) of every OBSERVED variable.

    The time-series observer of libcosimpy 0.0.6 holds the samples from t = 0 up to one step before the
    end; the final values come from a last-value observer.
    """
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for name, i in index.items()}
    series, last = CosimObserver.create_time_series(buffer_size=N_STEPS + 10), CosimObserver.create_last_value()
    execution.add_observer(series)
    execution.add_observer(last)
    for var in OBSERVED:
        inst, name = var.split(".", 1)
        series.start_time_series(index[inst], refs[inst][name], CosimVariableType.REAL)
    assert execution.step(N_STEPS)
    assert execution.status().current_time == N_STEPS * STEP_NS
    out = {}
    for var in OBSERVED:
        inst, name = var.split(".", 1)
        times, _, values = series.time_series_real_samples(index[inst], refs[inst][name], 0, N_STEPS + 1)
        if times[-1] != N_STEPS * STEP_NS:
            times = times + [N_STEPS * STEP_NS]
            values = values + last.last_real_values(index[inst], [refs[inst][name]])
        out[var] = (np.array(times), np.array(values))
    return out


def assert_same(ours, theirs):
    for var in OBSERVED:
        times, values = theirs[var]
        assert len(times) == N_STEPS + 1
        np.testing.assert_array_equal(np.round(ours.time * 1e9).astype(np.int64), times)
        # the same algorithm in another program (its own time arithmetic): an ulp of difference per step, carried
        # by the linear oscillator, adds up to at most N eps |x| over the N steps
        np.testing.assert_allclose(ours[var], values, rtol=0, atol=N_STEPS * np.finfo(float).eps * np.abs(values).max(),
                                   err_msg=var)


def test_jacobi_matches_libcosim_fixed_step(fmus):
    log_output_level(CosimLogLevel.WARNING)
    system = two_body(fmus)
    execution = CosimExecution.from_step_size(STEP_NS)
    index = {name: execution.add_local_slave(CosimLocalSlave(str(c.fmu), name))
             for name, c in system.components.items()}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for name, i in index.items()}
    for name, c in system.components.items():
        for var, value in c.parameters.items():
            execution.real_initial_value(index[name], refs[name][var], value)
    for c in system.connections:
        execution.connect_real_variables(index[c.source.instance], refs[c.source.instance][c.source.variable],
                                         index[c.target.instance], refs[c.target.instance][c.target.variable])
    theirs = run_libcosim(execution, index)

    ours = simulate(system, JacobiConfig(step_size=STEP_NS * 1e-9),
                    Experiment(stop_time=N_STEPS * STEP_NS * 1e-9, observe=OBSERVED))
    assert_same(ours, theirs)
    # a non-trivial check: both carry the same coupling error against the exact solution
    exact = two_body_exact(ours.time)
    assert np.max(np.abs(ours["mass1.x"] - exact[:, 0])) > 1e-4


OSP_MODEL = """<?xml version="1.0" encoding="utf-8"?>
<OspModelDescription xmlns="https://open-simulation-platform.com/OspModelDescription/1.0.0" version="1.0">
  <VariableGroups>
    {groups}
  </VariableGroups>
</OspModelDescription>
"""
MASS_GROUPS = """<LinearMechanicalPort name="port">
      <Force name="force"><Variable ref="F"/></Force>
      <LinearVelocity name="velocity"><Variable ref="v"/></LinearVelocity>
    </LinearMechanicalPort>"""
SPRING_GROUPS = """<LinearMechanicalPort name="end_a">
      <Force name="force_a"><Variable ref="F_a"/></Force>
      <LinearVelocity name="velocity_a"><Variable ref="v_a"/></LinearVelocity>
    </LinearMechanicalPort>
    <LinearMechanicalPort name="end_b">
      <Force name="force_b"><Variable ref="F_b"/></Force>
      <LinearVelocity name="velocity_b"><Variable ref="v_b"/></LinearVelocity>
    </LinearMechanicalPort>"""


def write_osp(folder, fmus, p=TWO):
    """OspSystemStructure.xml of the two-body oscillator: one group connection and one plain pair."""
    (folder / "PointMass_OspModelDescription.xml").write_text(OSP_MODEL.format(groups=MASS_GROUPS))
    (folder / "SpringDamper_OspModelDescription.xml").write_text(OSP_MODEL.format(groups=SPRING_GROUPS))

    def initial(values):
        return "".join(f'<InitialValue variable="{k}"><Real value="{v!r}"/></InitialValue>' for k, v in values.items())

    xml = f"""<?xml version="1.0" encoding="utf-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>{STEP_NS * 1e-9!r}</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="mass1" source="{fmus['PointMass']}">
      <InitialValues>{initial({'m': p['m1'], 'x0': p['x1'], 'v0': p['v1']})}</InitialValues></Simulator>
    <Simulator name="mass2" source="{fmus['PointMass']}">
      <InitialValues>{initial({'m': p['m2'], 'x0': p['x2'], 'v0': p['v2']})}</InitialValues></Simulator>
    <Simulator name="spring" source="{fmus['SpringDamper']}">
      <InitialValues>{initial({'k': p['k'], 'd': p['d'], 's0': p['s0']})}</InitialValues></Simulator>
  </Simulators>
  <Connections>
    <VariableGroupConnection>
      <VariableGroup simulator="spring" name="end_a"/>
      <VariableGroup simulator="mass1" name="port"/>
    </VariableGroupConnection>
    <VariableConnection><Variable simulator="mass2" name="F"/><Variable simulator="spring" name="F_b"/></VariableConnection>
    <VariableConnection><Variable simulator="mass2" name="v"/><Variable simulator="spring" name="v_b"/></VariableConnection>
  </Connections>
</OspSystemStructure>
"""
    path = folder / "OspSystemStructure.xml"
    path.write_text(xml)
    return path


def test_osp_file_runs_like_libcosim(fmus, tmp_path):
    log_output_level(CosimLogLevel.WARNING)
    path = write_osp(tmp_path, fmus)
    system = read_osp(path)
    assert system.experiment.step_size == pytest.approx(STEP_NS * 1e-9)
    assert list(system.bonds) == ["spring.end_a-mass1.port"]  # the group connection between two ports
    bond = system.bonds["spring.end_a-mass1.port"]
    assert (str(bond.effort), str(bond.flow)) == ("spring.F_a -> mass1.F", "mass1.v -> spring.v_a")
    assert {str(c) for c in system.connections} >= {"spring.F_b -> mass2.F", "mass2.v -> spring.v_b"}

    execution = CosimExecution.from_osp_config_file(str(path))
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    theirs = run_libcosim(execution, index)
    ours = simulate(system, JacobiConfig(step_size=system.experiment.step_size),
                    Experiment(stop_time=N_STEPS * STEP_NS * 1e-9, observe=OBSERVED))
    assert_same(ours, theirs)
