"""SoftLayer.fmu and the system files: the layer's own refusals, the three FMUs in one process without
shared code, the SSP (schema-valid, bonds, the Case 2 parameter set of each component) and libcosim loading
OspSystemStructure.xml."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from fmu_helpers import ERROR, OK
from softroll.fmus import BONDS, FMUS, OSP_FILE, SSP_FILE

SR = "{urn:softroll:powerbonds:1}"


def test_layer_refuses_structural_nx_and_bad_interface_parameter(open_slave):
    layer = open_slave("SoftLayer")
    n_top = sum(v.name.startswith("surface.uy[") for v in layer.md.modelVariables)
    assert {f"surface.{q}[{n_top}]" for q in ("uy", "Fn", "Ft")} <= set(layer.vars)
    assert layer.try_initialize(**{"layer.nx": 100}) == ERROR
    assert any("layer.nx is structural" in m and str(n_top) in m for m in layer.errors()), layer.logs
    other = open_slave("SoftLayer")
    assert other.try_initialize(**{"interface.mu_kinetic": 0.9}) == ERROR    # above mu_static = 0.8
    assert any("interface.mu_kinetic must be >= 0 and <= interface.mu_static = 0.8, got 0.9" in m for m in other.errors()), other.logs
    assert other.step(1e-4) == ERROR


def test_three_fmus_in_one_process_do_not_share_code(open_slave, unzipped):
    layer, disc, controller = open_slave("SoftLayer"), open_slave("Disc"), open_slave("Controller")
    for s in (layer, disc, controller):
        s.initialize()
    for _ in range(5):                     # a few coupled Jacobi steps: the disc rests on the layer
        pose = disc.get("contact.x", "contact.y", "contact.theta", "contact.v_x", "contact.v_y", "contact.omega")
        layer.set_many(dict(zip(("contact.x", "contact.y", "contact.theta", "contact.v_x", "contact.v_y",
                                 "contact.omega"), pose)))
        controller.set_many({"actuator.x": pose[0], "actuator.v": pose[3]})
        wrench = layer.get("contact.F_x", "contact.F_y", "contact.tau")
        disc.set_many({"contact.F_x": wrench[0], "contact.F_y": wrench[1], "contact.tau": wrench[2],
                       "actuator.F": controller.get("actuator.F")[0]})
        assert [s.step(1e-3) for s in (layer, disc, controller)] == [OK, OK, OK]
    # Each slave runs on its own copy of the helper, imported from the same FMU resources as the slave
    # (pythonfmu caches a slave module per process: all instances of one model share the first import).
    folders, bases = set(), set()
    for spec in FMUS:
        slave_module, support = sys.modules[spec.script[:-3]], sys.modules[f"{spec.bundle}.fmu_src"]
        assert Path(slave_module.__file__).parent == Path(support.__file__).parent.parent.parent
        base = getattr(slave_module, spec.model).__mro__[1]
        assert base.__module__ == f"{spec.bundle}.fmu_src.state_machine" and base is support.SoftrollSlave
        folders.add(Path(support.__file__).parent)
        bases.add(base)
    assert len(folders) == len(bases) == 3


def test_ssp_is_valid_with_connections_bonds_and_parameter_sets(fmu_dir):
    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(fmu_dir / SSP_FILE), validate=True)          # SSP 1.0 schema
    assert [e.name for e in ssd.system.elements] == [s.instance for s in FMUS]
    edges = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    for b in BONDS:
        assert (b.effort_side, b.effort, b.flow_side, b.effort) in edges
        assert (b.flow_side, b.flow, b.effort_side, b.flow) in edges
    assert ("disc", "actuator.x", "controller", "actuator.x") in edges and len(edges) == 12
    with zipfile.ZipFile(fmu_dir / SSP_FILE) as archive:
        root = ET.fromstring(archive.read("SystemStructure.ssd"))
        assert {f"resources/{s.model}.fmu" for s in FMUS} | {f"resources/{s.instance}.ssv" for s in FMUS} \
            <= set(archive.namelist())
    sources = {e.name: [b.source for b in e.parameterBindings] for e in ssd.system.elements}
    assert sources == {s.instance: [f"resources/{s.instance}.ssv"] for s in FMUS}   # bound on each component
    assert not ssd.system.parameterBindings                                      # none at system level
    bonds = {b.get("name"): (b.find(f"{SR}Effort").attrib, b.find(f"{SR}Flow").attrib)
             for b in root.iter(f"{SR}Bond")}
    assert bonds == {b.name: ({"element": b.effort_side, "connector": b.effort},
                              {"element": b.flow_side, "connector": b.flow}) for b in BONDS}


def test_case2_parameter_set_is_the_layer_equilibrium(fmu_dir, open_slave, tmp_path):
    from fmpy.ssp.ssd import read_ssv
    with zipfile.ZipFile(fmu_dir / SSP_FILE) as archive:
        archive.extractall(tmp_path)
    layer_values, disc_values = ({p.name: p.value for p in read_ssv(str(tmp_path / "resources" / f"{name}.ssv"),
                                                                      validate=True).parameters}
                                 for name in ("softlayer", "disc"))
    assert layer_values.pop("initial.equilibrium") == "true"
    weight, x_layer = float(layer_values["initial.weight"]), float(layer_values["initial.x"])
    x0, y0 = float(disc_values["x0"]), float(disc_values["y0"])
    assert weight == pytest.approx(5.0 * 9.81) and x0 == x_layer == 0.075
    assert 0.0546 < y0 < 0.0549                        # sunk into the 5 mm layer, ~0.4 mm (paper, Table I)
    default = open_slave("SoftLayer")                  # the FMU's own defaults are Case 2: it carries m g
    default.initialize()
    assert default.get("contact.F_y")[0] == pytest.approx(weight, rel=1e-6)
    layer = open_slave("SoftLayer")
    layer.initialize(**{"initial.equilibrium": True, "initial.x": 0.075, "initial.weight": weight})
    assert layer.get("contact.F_y")[0] == pytest.approx(weight, rel=1e-6)
    layer.set_many({"contact.x": 0.075, "contact.y": y0})
    assert layer.step(1e-4) == OK                      # the disc held at (x0, y0) stays carried
    assert layer.get("contact.F_y")[0] == pytest.approx(weight, rel=1e-3)


def test_libcosim_loads_and_steps_osp_system_structure(fmu_dir):
    script = textwrap.dedent(f"""
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        log_output_level(CosimLogLevel.WARNING)
        ex = CosimExecution.from_osp_config_file(osp_path={str(fmu_dir / OSP_FILE)!r})
        observer = CosimObserver.create_last_value()
        ex.add_observer(observer)
        disc = ex.slave_index_from_instance_name("disc")
        refs = {{v.name.decode(): v.reference for v in ex.slave_variables(disc)}}
        assert ex.step(5)
        print(ex.num_slaves(), *observer.last_real_values(disc, [refs["contact.y"], refs["contact.F_y"]]))
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    count, y, f_y = run.stdout.split()[-3:]
    assert int(count) == 3
    assert float(y) < 0.0549 and float(f_y) == pytest.approx(5.0 * 9.81, rel=1e-3)   # Case 2 values applied


def test_layer_pressed_step_by_step_in_fmpy_matches_the_static_solver(fmu_dir):
    """SoftLayer.fmu alone in fmpy.simulate_fmu, its disc motion from an input file: the layer starts
    undeformed (``initial.equilibrium`` off; its default is the Case 2 equilibrium), the disc is lowered from
    first touch to the static equilibrium of 49.05 N at the layer centre, then held. The force rises from zero
    through the ramp; the layer's contact force and its deformation at the end match the static solver
    within 1 %."""
    import numpy as np
    from fmpy import simulate_fmu

    from softroll.softlayer import ContactParameters, LayerModel, LayerParameters, solve_static

    layer, weight, x = LayerParameters(), 49.05, 0.125
    static = solve_static(LayerModel(layer), ContactParameters(), 0.05, x, weight)
    y_touch, y_eq = layer.thickness + 0.05, static.pose[1]
    ramp, hold = 0.2, 0.1
    v_y = (y_eq - y_touch) / ramp
    names = ["contact.x", "contact.y", "contact.theta", "contact.v_x", "contact.v_y", "contact.omega"]
    rows = [(0.0, x, y_touch, 0.0, 0.0, v_y, 0.0), (ramp, x, y_eq, 0.0, 0.0, v_y, 0.0),
            (ramp + 1e-9, x, y_eq, 0.0, 0.0, 0.0, 0.0), (ramp + hold, x, y_eq, 0.0, 0.0, 0.0, 0.0)]
    signals = np.array(rows, dtype=[("time", float)] + [(n, float) for n in names])
    result = simulate_fmu(str(fmu_dir / "SoftLayer.fmu"), stop_time=ramp + hold, output_interval=1e-3,
                          start_values={"initial.equilibrium": False}, input=signals,
                          output=["contact.F_y", "max_deformation"])
    assert result["contact.F_y"][0] == 0.0 and result["max_deformation"][0] == 0.0   # first touch: undeformed
    pressing = result["time"] <= ramp
    assert np.all(np.diff(result["contact.F_y"][pressing]) >= 0.0)                   # the force rises as it sinks
    assert result["contact.F_y"][-1] == pytest.approx(weight, rel=0.01)
    assert result["max_deformation"][-1] == pytest.approx(static.max_deformation, rel=0.01)
