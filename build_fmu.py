"""Build the softroll FMUs and system files: ``python build_fmu.py [--out DIR] [--force]``.

Writes into DIR (default ``dist/fmu`` under the repository root):

* ``SoftLayer.fmu``, ``Disc.fmu``, ``Controller.fmu`` — pythonfmu 0.7.0 co-simulation FMUs with
  canGetAndSetFMUstate and canSerializeFMUstate, each with ``resources/OspModelDescription.xml`` and a
  copy ``<Model>_OspModelDescription.xml`` beside it (where libcosim looks for it);
* ``SoftContactRolling.ssp`` — SSP 1.0: ``SystemStructure.ssd`` (the three components, all connections,
  the softroll power-bond annotation, a system-level parameter binding) with the FMUs and the parameter
  set ``Case2InitialEquilibrium.ssv`` in ``resources/``;
* ``OspSystemStructure.xml`` — libcosim's format: each bond as the ``VariableGroupConnection`` of the two
  OSP-IS ports named after it, the pose displacements as group connections, the Case 2 initial values;
* ``build_manifest.json`` — content hashes; only what changed is rebuilt.

Unique-name scheme: the FMUs share one interpreter in a host, so each FMU bundles only its own component
package (``disc``, ``controller`` or ``softlayer``), its slave script and its own copy of
``fmu_src/fmi_support.py`` staged as ``<package>_fmi_support.py``, the slave's one import line
``from fmu_src.fmi_support import ...`` being rewritten to it. pythonfmu itself is bundled identically in
all three. Each FMU is built in a fresh interpreter (``python -m pythonfmu build``) so that building
leaves no slave module cached in the caller's ``sys.modules``.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional, Sequence
from xml.etree import ElementTree as ET

__all__ = ["FMUS", "BONDS", "SIGNALS", "BuildError", "FmuSpec", "build_all", "is_stale",
           "case2_initial_equilibrium", "main"]

REPO = Path(__file__).resolve().parent
DEFAULT_OUT = REPO / "dist" / "fmu"
MANIFEST = "build_manifest.json"
SYSTEM_NAME = "SoftContactRolling"
SSP_FILE, OSP_FILE, SSV_FILE = f"{SYSTEM_NAME}.ssp", "OspSystemStructure.xml", "Case2InitialEquilibrium.ssv"
PYTHONFMU_FLAGS = ("--handle-state", "--serialize-state")   # canGetAndSetFMUstate, canSerializeFMUstate
START_TIME, STOP_TIME, STEP_SIZE = 0.0, 2.0, 1e-4            # [s], as the FMUs' DefaultExperiment
CASE2_X0, CASE2_MASS = 0.075, 5.0                            # Case 2: disc at x0 [m], mass [kg]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SR_NS = "urn:softroll:powerbonds:1"
OSP_MD_NS = "https://open-simulation-platform.com/OspModelDescription/1.0.0"
OSP_SS_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"


class BuildError(RuntimeError):
    """An FMU or system file could not be built; the message says which and why."""


@dataclass(frozen=True)
class FmuSpec:
    """One FMU: ``model`` (slave class = modelName = modelIdentifier = file stem), its ``instance`` name in
    the system, its slave ``script`` in fmu_src and the one component ``package`` it bundles."""

    model: str
    instance: str
    script: str
    package: str

    @property
    def support_module(self) -> str:
        """Name under which this FMU bundles its copy of ``fmi_support``."""
        return f"{self.package}_fmi_support"


FMUS = (
    FmuSpec("SoftLayer", "layer", "softlayer_slave.py", "softlayer"),
    FmuSpec("Disc", "disc", "disc_slave.py", "disc"),
    FmuSpec("Controller", "controller", "controller_slave.py", "controller"),
)


@dataclass(frozen=True)
class Bond:
    """Power bond ``name``: ``effort_side`` outputs ``effort`` to ``flow_side``, which outputs ``flow`` back
    (same variable names on both sides, per the softroll port convention)."""

    name: str
    effort_side: str
    flow_side: str
    effort: str
    flow: str


BONDS = (
    Bond("contact_x", "layer", "disc", "contact.F_x", "contact.v_x"),
    Bond("contact_y", "layer", "disc", "contact.F_y", "contact.v_y"),
    Bond("contact_rz", "layer", "disc", "contact.tau", "contact.omega"),
    Bond("actuator", "controller", "disc", "actuator.F", "actuator.v"),
)
#: Plain signal connections (quasi-port displacements): (from instance, variable, to instance).
SIGNALS = (
    ("disc", "contact.x", "layer"),
    ("disc", "contact.y", "layer"),
    ("disc", "contact.theta", "layer"),
    ("disc", "actuator.x", "controller"),
)


# ---------------------------------------------------------------------------- OSP-IS variable groups
def _port(kind: str, name: str, effort: tuple[str, ...], flow_or_disp: tuple[str, ...]) -> ET.Element:
    """OSP-IS port (effort + flow) or quasi-port (effort + displacement) group with nested groups."""
    sub = {"LinearMechanicalPort": ("Force", "LinearVelocity", "force", "velocity"),
           "AngularMechanicalPort": ("Torque", "AngularVelocity", "torque", "velocity"),
           "LinearMechanicalQuasiPort": ("Force", "LinearDisplacement", "force", "displacement"),
           "AngularMechanicalQuasiPort": ("Torque", "AngularDisplacement", "torque", "displacement")}[kind]
    group = ET.Element(kind, name=name)
    for tag, suffix, refs in ((sub[0], sub[2], effort), (sub[1], sub[3], flow_or_disp)):
        child = ET.SubElement(group, tag, name=f"{name}_{suffix}")
        for ref in refs:
            ET.SubElement(child, "Variable", ref=ref)
    return group


def _contact_groups() -> list[ET.Element]:
    """The contact bonds and pose quasi-ports, identical on the layer and the disc."""
    return [
        _port("LinearMechanicalPort", "contact_x", ("contact.F_x",), ("contact.v_x",)),
        _port("LinearMechanicalPort", "contact_y", ("contact.F_y",), ("contact.v_y",)),
        _port("AngularMechanicalPort", "contact_rz", ("contact.tau",), ("contact.omega",)),
        _port("LinearMechanicalQuasiPort", "contact_xy", ("contact.F_x", "contact.F_y"), ("contact.x", "contact.y")),
        _port("AngularMechanicalQuasiPort", "contact_rz_pose", ("contact.tau",), ("contact.theta",)),
    ]


def _actuator_groups() -> list[ET.Element]:
    return [_port("LinearMechanicalPort", "actuator", ("actuator.F",), ("actuator.v",)),
            _port("LinearMechanicalQuasiPort", "actuator_pose", ("actuator.F",), ("actuator.x",))]


#: Group connections of the displacements (nested quasi-port groups), from the disc to the other side.
DISPLACEMENT_GROUPS = (("contact_xy_displacement", "layer"), ("contact_rz_pose_displacement", "layer"),
                       ("actuator_pose_displacement", "controller"))


def osp_model_description(model: str) -> bytes:
    """``OspModelDescription.xml`` (OSP-IS 1.0) of one FMU: its bond ports and pose quasi-ports."""
    groups = {"SoftLayer": _contact_groups(), "Disc": _contact_groups() + _actuator_groups(),
              "Controller": _actuator_groups()}[model]
    root = ET.Element("OspModelDescription", xmlns=OSP_MD_NS, version="1.0")
    ET.SubElement(root, "VariableGroups").extend(groups)
    return _xml_bytes(root)


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


# ---------------------------------------------------------------------------- staging and hashing
def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise BuildError(f"package '{name}' not found (install softroll or run from the repository root)")
    return Path(list(spec.submodule_search_locations)[0])


def _staged_files(spec: FmuSpec) -> dict[str, bytes]:
    """Every file the FMU bundles besides pythonfmu, by path relative to the FMU's resources/."""
    src = _package_dir("fmu_src")
    script = (src / spec.script).read_text(encoding="utf-8")
    line = "from fmu_src.fmi_support import "
    if script.count(line) != 1:
        raise BuildError(f"{spec.script} must import the helpers with exactly one line '{line}...'")
    script = script.replace(line, f"from {spec.support_module} import ")
    if "fmu_src" in script:
        raise BuildError(f"{spec.script} still refers to fmu_src after staging; only '{line}...' is rewritten")
    files = {spec.script: script.encode(), f"{spec.support_module}.py": (src / "fmi_support.py").read_bytes()}
    package = _package_dir(spec.package)
    for path in sorted(package.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            files[f"{spec.package}/{path.relative_to(package).as_posix()}"] = path.read_bytes()
    return files


def _digest(parts: Iterable[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    for name, data in parts:
        h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def _fmu_hash(spec: FmuSpec, files: dict[str, bytes]) -> str:
    import pythonfmu
    extra = {"pythonfmu": pythonfmu.__version__.encode(), "flags": " ".join(PYTHONFMU_FLAGS).encode(),
             "osp": osp_model_description(spec.model)}
    return _digest(sorted({**files, **{f"<{k}>": v for k, v in extra.items()}}.items()))


def _build_one(spec: FmuSpec, files: dict[str, bytes], out_dir: Path) -> Path:
    """Stage ``files``, run ``python -m pythonfmu build`` in a fresh interpreter, add the OSP description."""
    with tempfile.TemporaryDirectory(prefix=f"softroll_{spec.instance}_") as tmp:
        stage, dest = Path(tmp) / "stage", Path(tmp) / "out"
        for name, data in files.items():
            (stage / name).parent.mkdir(parents=True, exist_ok=True)
            (stage / name).write_bytes(data)
        project = [str(stage / spec.support_module) + ".py", str(stage / spec.package)]
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(stage / spec.script), "-d", str(dest),
               *PYTHONFMU_FLAGS, *project]
        run = subprocess.run(cmd, cwd=stage, capture_output=True, text=True)
        built = dest / f"{spec.model}.fmu"
        if run.returncode != 0 or not built.is_file():
            raise BuildError(f"building {spec.model}.fmu failed (exit {run.returncode}):\n{run.stderr[-3000:]}")
        with zipfile.ZipFile(built, "a", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("resources/OspModelDescription.xml", osp_model_description(spec.model))
        target = out_dir / f"{spec.model}.fmu"
        shutil.move(str(built), str(target))
    (out_dir / f"{spec.model}_OspModelDescription.xml").write_bytes(osp_model_description(spec.model))
    return target


# ---------------------------------------------------------------------------- Case 2 initial equilibrium
def case2_initial_equilibrium(x0: float = CASE2_X0, mass: float = CASE2_MASS) -> dict[str, dict[str, object]]:
    """Initial values of Case 2 per instance: the disc of ``mass`` [kg] at rest in static equilibrium on the
    layer at ``x0`` [m] (default parameters otherwise), from ``softlayer.statics.solve_static``.

    The disc starts at the equilibrium pose (x0, y0, theta0); the layer FMU is told to set the same
    equilibrium itself at initialisation (``initial.equilibrium`` with ``initial.x``, ``initial.weight``
    through ``LayerStepper.set_equilibrium``); the trajectory starts at x0.
    """
    from disc import DiscParameters
    from softlayer.model import LayerModel
    from softlayer.parameters import ContactParameters, LayerParameters
    from softlayer.statics import solve_static

    disc = DiscParameters(mass=mass)
    solution = solve_static(LayerModel(LayerParameters()), ContactParameters(), disc.radius, x0, disc.weight)
    x, y, theta = (float(v) for v in solution.pose)
    return {
        "layer": {"initial.equilibrium": True, "initial.x": x, "initial.weight": disc.weight,
                  "disc_radius": disc.radius},
        "disc": {"mass": disc.mass, "radius": disc.radius, "x0": x, "y0": y, "theta0": theta},
        "controller": {"trajectory.start": x},
    }


# ---------------------------------------------------------------------------- system files
def _variables(fmu: Path):
    from fmpy import read_model_description
    return read_model_description(str(fmu)).modelVariables


def _typed(parent: ET.Element, ns: str, value: object, unit: Optional[str] = None) -> ET.Element:
    """``<ns:Real value= unit=>`` / ``Integer`` / ``Boolean`` child carrying ``value``."""
    if isinstance(value, bool):
        return ET.SubElement(parent, f"{{{ns}}}Boolean", value=str(value).lower())
    if isinstance(value, int):
        return ET.SubElement(parent, f"{{{ns}}}Integer", value=str(value))
    element = ET.SubElement(parent, f"{{{ns}}}Real", value=repr(float(value)))
    if unit:
        element.set("unit", unit)
    return element


def _units_of(fmus: dict[str, Path]) -> dict[str, dict[str, int]]:
    from fmu_src.fmi_support import UNITS
    used = {v.unit for fmu in fmus.values() for v in _variables(fmu) if getattr(v, "unit", None)}
    return {u: UNITS[u] for u in sorted(used)}


def _unit_definitions(parent: ET.Element, tag: str, units: dict[str, dict[str, int]]) -> None:
    """``<ssc:Unit name><ssc:BaseUnit .../></ssc:Unit>`` list under ``parent`` (SSD or SSV ``Units``)."""
    unit_list = ET.SubElement(parent, tag)
    for name, exponents in units.items():
        unit = ET.SubElement(unit_list, f"{{{SSC_NS}}}Unit", name=name)
        ET.SubElement(unit, f"{{{SSC_NS}}}BaseUnit", {k: str(v) for k, v in exponents.items()})


def write_ssv(path: Path, values: dict[str, dict[str, object]], units: dict[str, dict[str, str]]) -> None:
    """SSV 1.0 parameter set with hierarchical names ``<instance>.<variable>``; ``units[instance][var]``."""
    from fmu_src.fmi_support import UNITS
    ET.register_namespace("ssv", SSV_NS)
    ET.register_namespace("ssc", SSC_NS)
    root = ET.Element(f"{{{SSV_NS}}}ParameterSet", version="1.0", name=path.stem)
    parameters = ET.SubElement(root, f"{{{SSV_NS}}}Parameters")
    for instance, items in values.items():
        for name, value in items.items():
            p = ET.SubElement(parameters, f"{{{SSV_NS}}}Parameter", name=f"{instance}.{name}")
            _typed(p, SSV_NS, value, units[instance].get(name))
    used = sorted({units[i][n] for i, items in values.items() for n in items if n in units[i]})
    _unit_definitions(root, f"{{{SSV_NS}}}Units", {u: UNITS[u] for u in used})
    path.write_bytes(_xml_bytes(root))


def write_ssd(fmus: dict[str, Path], units: dict[str, dict[str, int]]) -> bytes:
    """``SystemStructure.ssd`` (SSP 1.0) of the three components with the FMUs under ``resources/``."""
    for prefix, ns in (("ssd", SSD_NS), ("ssc", SSC_NS), ("sr", SR_NS), ("osp", OSP_SSP_NS)):
        ET.register_namespace(prefix, ns)
    d, c = f"{{{SSD_NS}}}", f"{{{SSC_NS}}}"
    root = ET.Element(f"{d}SystemStructureDescription", version="1.0", name=SYSTEM_NAME)
    system = ET.SubElement(root, f"{d}System", name=SYSTEM_NAME,
                           description="Rigid disc rolling on a soft FE layer, pushed by a PD controller")
    bindings = ET.SubElement(system, f"{d}ParameterBindings")
    ET.SubElement(bindings, f"{d}ParameterBinding", source=f"resources/{SSV_FILE}")
    elements = ET.SubElement(system, f"{d}Elements")
    kinds = {"input": "input", "output": "output", "parameter": "parameter",
             "calculatedParameter": "calculatedParameter"}
    for spec in FMUS:
        component = ET.SubElement(elements, f"{d}Component", name=spec.instance,
                                  type="application/x-fmu-sharedlibrary", source=f"resources/{spec.model}.fmu")
        connectors = ET.SubElement(component, f"{d}Connectors")
        for v in _variables(fmus[spec.model]):
            if v.causality in kinds:
                connector = ET.SubElement(connectors, f"{d}Connector", name=v.name, kind=kinds[v.causality])
                typed = ET.SubElement(connector, f"{c}{v.type}")
                if v.type == "Real" and v.unit:
                    typed.set("unit", v.unit)
    connections = ET.SubElement(system, f"{d}Connections")
    pairs = [(b.effort_side, b.effort, b.flow_side) for b in BONDS] + \
            [(b.flow_side, b.flow, b.effort_side) for b in BONDS] + list(SIGNALS)
    for start, variable, end in pairs:
        ET.SubElement(connections, f"{d}Connection", startElement=start, startConnector=variable,
                      endElement=end, endConnector=variable)
    annotation = ET.SubElement(ET.SubElement(system, f"{d}Annotations"), f"{c}Annotation",
                               type="org.softroll.powerbonds")
    bonds = ET.SubElement(annotation, f"{{{SR_NS}}}PowerBonds")
    for b in BONDS:
        bond = ET.SubElement(bonds, f"{{{SR_NS}}}Bond", name=b.name)
        ET.SubElement(bond, f"{{{SR_NS}}}Effort", element=b.effort_side, connector=b.effort)
        ET.SubElement(bond, f"{{{SR_NS}}}Flow", element=b.flow_side, connector=b.flow)
    _unit_definitions(root, f"{d}Units", units)
    experiment = ET.SubElement(root, f"{d}DefaultExperiment", startTime=repr(START_TIME), stopTime=repr(STOP_TIME))
    osp = ET.SubElement(ET.SubElement(experiment, f"{d}Annotations"), f"{c}Annotation",
                        type="com.opensimulationplatform")      # libcosim's SSP loader needs the base step
    ET.SubElement(ET.SubElement(osp, f"{{{OSP_SSP_NS}}}Algorithm"), f"{{{OSP_SSP_NS}}}FixedStepAlgorithm",
                  baseStepSize=repr(STEP_SIZE))
    return _xml_bytes(root)


def write_osp_system_structure(path: Path, values: dict[str, dict[str, object]]) -> None:
    """``OspSystemStructure.xml`` for libcosim, FMU sources relative to it."""
    ET.register_namespace("", OSP_SS_NS)
    o = f"{{{OSP_SS_NS}}}"
    root = ET.Element(f"{o}OspSystemStructure", version="0.1")
    ET.SubElement(root, f"{o}StartTime").text = repr(START_TIME)
    ET.SubElement(root, f"{o}BaseStepSize").text = repr(STEP_SIZE)
    ET.SubElement(root, f"{o}Algorithm").text = "fixedStep"
    simulators = ET.SubElement(root, f"{o}Simulators")
    for spec in FMUS:
        simulator = ET.SubElement(simulators, f"{o}Simulator", name=spec.instance, source=f"{spec.model}.fmu")
        initial = ET.SubElement(simulator, f"{o}InitialValues")
        for name, value in values.get(spec.instance, {}).items():
            _typed(ET.SubElement(initial, f"{o}InitialValue", variable=name), OSP_SS_NS, value)
    connections = ET.SubElement(root, f"{o}Connections")
    connections.append(ET.Comment(
        " Each power bond is the VariableGroupConnection of the two OSP-IS ports named after it (effort side "
        "first); the pose displacements follow. No powerBond attribute: the libcosim of libcosimpy 0.0.6 "
        "rejects it on a port group connection and accepts only one powerBond pair of VariableConnections. "))
    groups = [(b.effort_side, b.name, b.flow_side, b.name) for b in BONDS] + \
             [("disc", name, other, name) for name, other in DISPLACEMENT_GROUPS]
    for sim_a, group_a, sim_b, group_b in groups:
        connection = ET.SubElement(connections, f"{o}VariableGroupConnection")
        ET.SubElement(connection, f"{o}VariableGroup", simulator=sim_a, name=group_a)
        ET.SubElement(connection, f"{o}VariableGroup", simulator=sim_b, name=group_b)
    path.write_bytes(_xml_bytes(root))


def _write_system(out_dir: Path, fmus: dict[str, Path], values: dict[str, dict[str, object]]) -> list[Path]:
    units = _units_of(fmus)
    var_units = {spec.instance: {v.name: v.unit for v in _variables(fmus[spec.model]) if getattr(v, "unit", None)}
                 for spec in FMUS}
    with tempfile.TemporaryDirectory(prefix="softroll_ssp_") as tmp:
        ssv = Path(tmp) / SSV_FILE
        write_ssv(ssv, values, var_units)
        ssp = out_dir / SSP_FILE
        with zipfile.ZipFile(ssp, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("SystemStructure.ssd", write_ssd(fmus, units))
            archive.write(ssv, f"resources/{SSV_FILE}")
            for spec in FMUS:
                archive.write(fmus[spec.model], f"resources/{spec.model}.fmu")
        shutil.copy(ssv, out_dir / SSV_FILE)
    osp = out_dir / OSP_FILE
    write_osp_system_structure(osp, values)
    return [ssp, osp]


# ---------------------------------------------------------------------------- library API
def _select(models: Optional[Sequence[str]]) -> list[FmuSpec]:
    known = {s.model: s for s in FMUS}
    unknown = set(models or ()) - set(known)
    if unknown:
        raise ValueError(f"models must be among {sorted(known)}, got {sorted(unknown)}")
    return [known[m] for m in models] if models else list(FMUS)


def _system_hash(fmu_hashes: dict[str, str]) -> str:
    parts = [(f"<fmu {k}>", v.encode()) for k, v in sorted(fmu_hashes.items())]
    parts.append(("<build_fmu.py>", Path(__file__).read_bytes()))
    for package in ("softlayer", "disc"):          # the Case 2 equilibrium depends on them
        root = _package_dir(package)
        parts += [(f"{package}/{p.relative_to(root)}", p.read_bytes()) for p in sorted(root.rglob("*.py"))
                  if "__pycache__" not in p.parts]
    return _digest(parts)


def _load_manifest(out_dir: Path) -> dict:
    try:
        return json.loads((out_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}


def _current(out_dir: Path, specs: list[FmuSpec]) -> tuple[dict[str, dict[str, bytes]], dict[str, str]]:
    files = {s.model: _staged_files(s) for s in specs}
    return files, {s.model: _fmu_hash(s, files[s.model]) for s in specs}


def is_stale(out_dir: Optional[Path] = None) -> bool:
    """True if any FMU or system file in ``out_dir`` (default dist/fmu) is missing or out of date."""
    out_dir = Path(out_dir) if out_dir else DEFAULT_OUT
    manifest = _load_manifest(out_dir)
    _, hashes = _current(out_dir, list(FMUS))
    if any(manifest.get("fmus", {}).get(m) != h or not (out_dir / f"{m}.fmu").is_file() for m, h in hashes.items()):
        return True
    return manifest.get("system") != _system_hash(hashes) or not all(
        (out_dir / f).is_file() for f in (SSP_FILE, OSP_FILE, SSV_FILE))


def build_all(out_dir: Optional[Path] = None, force: bool = False, *,
              models: Optional[Sequence[str]] = None, log=print) -> list[Path]:
    """Build what changed; return the FMU paths, then the SSP and OspSystemStructure.xml paths.

    Parameters
    ----------
    out_dir : Path | None — output folder (default ``dist/fmu`` under the repository root)
    force : bool — rebuild everything
    models : sequence of str | None — only these FMUs (e.g. ``("Disc", "Controller")``); the system files
        need all three and are written only when ``models`` is None
    log : callable — receives one line per rebuilt artefact (``None`` for silence)
    """
    out_dir = Path(out_dir) if out_dir else DEFAULT_OUT
    out_dir.mkdir(parents=True, exist_ok=True)
    specs = _select(models)
    manifest = _load_manifest(out_dir)
    known = manifest.setdefault("fmus", {})
    files, hashes = _current(out_dir, specs)
    fmus: dict[str, Path] = {}
    rebuilt = False
    for spec in specs:
        target = out_dir / f"{spec.model}.fmu"
        if force or known.get(spec.model) != hashes[spec.model] or not target.is_file():
            rebuilt = True
            known.pop(spec.model, None)
            _build_one(spec, files[spec.model], out_dir)
            known[spec.model] = hashes[spec.model]
            (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2))
            if log:
                log(f"built {target}")
        fmus[spec.model] = target
    written = [fmus[s.model] for s in specs]
    if models is None:
        system = _system_hash(hashes)
        outputs = [out_dir / f for f in (SSP_FILE, OSP_FILE, SSV_FILE)]
        if rebuilt or manifest.get("system") != system or not all(p.is_file() for p in outputs):
            manifest.pop("system", None)
            _write_system(out_dir, fmus, case2_initial_equilibrium())
            manifest["system"] = system
            if log:
                log(f"wrote {outputs[0]}, {outputs[1]}")
        written += outputs[:2]
    (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2))
    return written


def main(argv: Optional[Sequence[str]] = None) -> int:
    """CLI: build into ``--out`` (default dist/fmu) and print the paths; exit 1 on a build error."""
    parser = argparse.ArgumentParser(description="Build the softroll FMUs, SSP and OspSystemStructure.xml.")
    parser.add_argument("--out", type=Path, default=None, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--force", action="store_true", help="rebuild everything")
    args = parser.parse_args(argv)
    try:
        paths = build_all(args.out, args.force, log=None)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
