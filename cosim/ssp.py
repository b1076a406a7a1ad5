"""Read and write a :class:`~cosim.system.System` as SSP 1.0: a ``.ssp`` archive or a ``SystemStructure.ssd``.

Reading and writing live side by side so that they cannot drift: :func:`write_ssp` writes exactly what
:func:`read_ssp` reads (tested round trip).

Supported: ``ssd:Component`` elements (FMUs), ``ssd:Connection`` between component connectors, parameter
values from ``ssd:ParameterBinding`` (external ``.ssv`` files or inline ``ssv:ParameterSet``, on components
or on the system with ``component.variable`` names), ``ssd:DefaultExperiment``, and the softroll power-bond
annotation on the ``ssd:System``::

    <ssc:Annotation type="org.softroll.powerbonds">
      <sr:PowerBonds xmlns:sr="urn:softroll:powerbonds:1">
        <sr:Bond name="contact_x">
          <sr:Effort element="softlayer" connector="contact.F_x"/>   <!-- element that OUTPUTS the effort -->
          <sr:Flow element="disc" connector="contact.v_x"/>      <!-- element that OUTPUTS the flow -->
        </sr:Bond>
      </sr:PowerBonds>
    </ssc:Annotation>

Namespaces are matched by local name, so files with or without namespace prefixes are read alike. A
missing or malformed attribute is a SystemDefinitionError naming the file, the element and the attribute; so
is a default experiment out of range (a start or stop time not finite, a stop not after the start, a step not
> 0 and finite). Each bound parameter value is checked against its FMU's variable as it is read
(``System.check_parameter``: a known, settable variable of the value's type), the error naming the file, the
``.ssv`` source and the parameter.
An archive is extracted only if none of its members leaves the extraction folder (``..``, absolute paths)
and their total size is at most ``max_bytes`` (MAX_EXTRACT_BYTES by default).
The writer binds each component's parameter values on the component itself (``resources/<name>.ssv``):
that is where libcosim, ecos and fmpy look for them.
"""
from __future__ import annotations

import logging
import math
import shutil
import tempfile
import weakref
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Mapping
from urllib.parse import unquote, urlparse
from xml.etree import ElementTree
from xml.etree.ElementTree import Element, SubElement

from .system import DefaultExperiment, ParameterValue, System, SystemDefinitionError

__all__ = ["MAX_EXTRACT_BYTES", "POWER_BOND_ANNOTATION", "read_ssp", "read_ssv", "write_ssp", "write_ssv"]

_log = logging.getLogger("cosim.ssp")
POWER_BOND_ANNOTATION = "org.softroll.powerbonds"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
BONDS_NS = "urn:softroll:powerbonds:1"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: OMSimulator's annotations; its CLI needs the system's SimulationInformation as the system's first annotation
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION = "org.openmodelica"
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: the largest total size [bytes] of the members of an SSP archive that :func:`read_ssp` extracts
MAX_EXTRACT_BYTES = 2 * 1024**3


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _children(element, name: str) -> list:
    return [c for c in element if _local(c.tag) == name] if element is not None else []


def _child(element, name: str):
    found = _children(element, name)
    return found[0] if found else None


def _describe(element) -> str:
    """``<Tag name="...">`` of ``element``, for messages."""
    name = element.get("name")
    return f"<{_local(element.tag)}" + (f' name="{name}"' if name else "") + ">"


def _attribute(element, name: str, where) -> str:
    """Attribute ``name`` of ``element``, required: SystemDefinitionError naming the file ``where``, the
    element and the attribute if it is missing or empty."""
    value = element.get(name)
    if not value:
        raise SystemDefinitionError(f"{where}: {_describe(element)} has no '{name}' attribute")
    return value


def _number(element, name: str, where, default: float | None = None) -> float | None:
    """Attribute ``name`` of ``element`` as a float (``default`` if absent); the error names the file, the
    element and the attribute."""
    text = element.get(name)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        raise SystemDefinitionError(f"{where}: {_describe(element)} attribute '{name}' = {text!r} is not a "
                                    f"number") from None


def _experiment(where, start: float, stop: float | None, step: float | None,
                names: tuple[str, str, str]) -> DefaultExperiment:
    """The DefaultExperiment of ``start``, ``stop`` and ``step`` [s] read from the file ``where`` (``names``:
    their elements or attributes there): the start finite, the stop finite and after it, the step > 0 and finite;
    otherwise a SystemDefinitionError naming the file and the element."""
    if not math.isfinite(start):
        raise SystemDefinitionError(f"{where}: {names[0]} = {start!r} s must be finite")
    if stop is not None and not (math.isfinite(stop) and stop > start):
        raise SystemDefinitionError(f"{where}: {names[1]} = {stop!r} s must be finite and after the start time "
                                    f"{start:g} s")
    if step is not None and not (math.isfinite(step) and step > 0):
        raise SystemDefinitionError(f"{where}: {names[2]} = {step!r} s must be > 0 s and finite")
    return DefaultExperiment(start, stop, step)


@contextmanager
def _in_file(where):
    """Prefix the message of a ValueError raised in the block with the file ``where``, unless it names it
    already (errors of System.add_component, connect, ... know no file); a SystemDefinitionError keeps its
    type, another ValueError becomes one."""
    try:
        yield
    except ValueError as exc:
        if str(where) in str(exc):
            raise
        kind = type(exc) if isinstance(exc, SystemDefinitionError) else SystemDefinitionError
        raise kind(f"{where}: {exc}") from exc


def _parse(path: Path):
    try:
        return ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise SystemDefinitionError(f"cannot read {path}: {exc}") from exc


def _resolve(base: Path, uri: str) -> Path:
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        return Path(unquote(parsed.path))
    if parsed.scheme not in ("", "file") and len(parsed.scheme) > 1:
        raise SystemDefinitionError(f"unsupported source URI {uri!r} (only relative paths and file: URIs)")
    return base / unquote(uri)


def _value(element, where="?") -> ParameterValue:
    """The typed value of a ``<Real value=...>`` (``Integer``, ``Boolean``, ``String``, ``Enumeration``)
    element of the file ``where``."""
    kind, value = _local(element.tag), element.get("value")
    if value is None:
        raise SystemDefinitionError(f"{where}: <{kind}> has no 'value' attribute")
    try:
        if kind == "Real":
            return float(value)
        if kind in ("Integer", "Enumeration"):
            return int(value)
    except ValueError:
        raise SystemDefinitionError(f"{where}: <{kind}> attribute 'value' = {value!r} is not "
                                    f"{'a number' if kind == 'Real' else 'an integer'}") from None
    if kind == "Boolean":
        if value.strip().lower() not in ("true", "false", "1", "0"):
            raise SystemDefinitionError(f"{where}: <Boolean> attribute 'value' = {value!r} is not true or false")
        return value.strip().lower() in ("true", "1")
    if kind == "String":
        return value
    raise SystemDefinitionError(f"{where}: unsupported parameter type <{kind}>")


def _parameter_set(parameter_set, where="?") -> dict[str, ParameterValue]:
    values = {}
    for p in _children(_child(parameter_set, "Parameters"), "Parameter"):
        name = _attribute(p, "name", where)
        typed = [c for c in p if _local(c.tag) in ("Real", "Integer", "Boolean", "String", "Enumeration")]
        if not typed:
            raise SystemDefinitionError(f"{where}: parameter '{name}' has no value")
        values[name] = _value(typed[0], where)
    return values


def read_ssv(path: str | Path) -> dict[str, ParameterValue]:
    """Parameter values (name -> value) of an SSV ``ssv:ParameterSet`` file."""
    root = _parse(Path(path))
    if _local(root.tag) != "ParameterSet":
        raise SystemDefinitionError(f"{path} is not an SSV file (root <{_local(root.tag)}>)")
    return _parameter_set(root, path)


def _bindings(element, base: Path, where="?") -> dict[str, tuple[ParameterValue, str]]:
    """The parameter values bound on ``element`` of the file ``where``: name -> (value, where it is bound: the
    file and the ``.ssv`` source as written there, or the file for an inline parameter set)."""
    values: dict[str, tuple[ParameterValue, str]] = {}
    for binding in _children(_child(element, "ParameterBindings"), "ParameterBinding"):
        if _child(binding, "ParameterMapping") is not None:
            raise SystemDefinitionError(f"{where}: ssd:ParameterMapping is not supported")
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        if source:
            found, origin = read_ssv(_resolve(base, source)), f"{where}: {source}"
        else:
            inline = _child(binding, "ParameterValues")
            found = _parameter_set(_child(inline, "ParameterSet"), where) if inline is not None else {}
            origin = str(where)
        for name, value in found.items():
            values[name[len(prefix):] if prefix and name.startswith(prefix) else name] = value, origin
    return values


def _check_bound(system: System, instance: str, bound: Mapping[str, tuple[ParameterValue, str]]) -> None:
    """Check the values bound on component ``instance`` against its FMU's variables as they are read
    (``System.check_parameter``), the error prefixed by where each is bound."""
    for name, (value, origin) in bound.items():
        try:
            system.check_parameter(instance, name, value)
        except SystemDefinitionError as exc:
            raise SystemDefinitionError(f"{origin}: {exc}") from None


def _extract(path: Path, base: Path, max_bytes: int) -> None:
    """Extract the SSP archive ``path`` into ``base``, refusing a member that would leave ``base`` (absolute,
    ``..``, a drive) and members of more than ``max_bytes`` in all, before anything is written."""
    with zipfile.ZipFile(path) as archive:
        members = archive.infolist()
        for m in members:
            parts = m.filename.replace("\\", "/").split("/")
            if parts[0] == "" or ".." in parts or ":" in parts[0]:
                raise SystemDefinitionError(f"{path}: member {m.filename!r} would be extracted outside the "
                                            f"folder; refused")
        total = sum(m.file_size for m in members)
        if total > max_bytes:
            raise SystemDefinitionError(f"{path}: its members hold {total} bytes, more than the limit of "
                                        f"{max_bytes} bytes; refused")
        archive.extractall(base)


def read_ssp(path: str | Path, extract_dir: str | Path | None = None,
             max_bytes: int = MAX_EXTRACT_BYTES) -> System:
    """Read a system from an SSP archive (``.ssp``) or a system structure description (``.ssd``).

    Parameters
    ----------
    path : str | Path — ``.ssp`` zip (its ``SystemStructure.ssd`` is read) or ``.ssd`` file
    extract_dir : str | Path | None — where a ``.ssp`` is unpacked. None: a new temporary folder, removed
        when the returned System is garbage-collected or the interpreter exits, and at once if reading
        fails (the FMUs are referenced there, so keep the System while you simulate it)
    max_bytes : int — the largest total size [bytes] of the archive's members (a larger one is refused)

    Returns
    -------
    System — components, connections, power bonds and the default experiment; not yet validated.

    Raises
    ------
    SystemDefinitionError — a bad file (naming the file, the element and the attribute), a member that
    would leave the extraction folder, an archive over ``max_bytes``
    """
    path = Path(path)
    if not zipfile.is_zipfile(path):
        with _in_file(path):
            return _read_ssd(path, path.parent)
    temporary = extract_dir is None
    base = Path(tempfile.mkdtemp(prefix="cosim_ssp_")) if temporary else Path(extract_dir)
    try:
        _extract(path, base, max_bytes)
        label = f"{path}:SystemStructure.ssd"
        with _in_file(label):
            system = _read_ssd(base / "SystemStructure.ssd", base, label)
    except BaseException:
        if temporary:
            shutil.rmtree(base, ignore_errors=True)
        raise
    if temporary:
        weakref.finalize(system, shutil.rmtree, str(base), True)
    return system


def _read_ssd(ssd: Path, base: Path, label: str | None = None) -> System:
    """The System of the SSD file ``ssd`` (sources relative to ``base``; ``label`` names it in messages)."""
    where = label or str(ssd)
    root = _parse(ssd)
    if _local(root.tag) != "SystemStructureDescription":
        raise SystemDefinitionError(f"{where} is not an SSD file (root <{_local(root.tag)}>)")
    xml_system = _child(root, "System")
    if xml_system is None:
        raise SystemDefinitionError(f"{where} has no <ssd:System>")
    system = System(xml_system.get("name") or root.get("name") or ssd.stem)

    experiment = _child(root, "DefaultExperiment")
    if experiment is not None:
        fixed = [f for a in _children(_child(experiment, "Annotations"), "Annotation")
                 for alg in _children(a, "Algorithm") for f in _children(alg, "FixedStepAlgorithm")]
        at, step_at = _describe(experiment), _describe(fixed[0]) if fixed else ""
        names = (f"{at} attribute 'startTime'", f"{at} attribute 'stopTime'", f"{step_at} attribute 'baseStepSize'")
        system.experiment = _experiment(where, _number(experiment, "startTime", where, 0.0),
                                        _number(experiment, "stopTime", where),
                                        _number(fixed[0], "baseStepSize", where) if fixed else None, names)

    kinds: dict[tuple[str, str], str] = {}
    for element in _children(_child(xml_system, "Elements"), "Component"):
        name, source = _attribute(element, "name", where), _attribute(element, "source", where)
        kind = element.get("type", "application/x-fmu-sharedlibrary")
        if kind != "application/x-fmu-sharedlibrary":
            raise SystemDefinitionError(f"{where}: component '{name}': type {kind!r} is not supported (FMUs only)")
        bound = _bindings(element, base, where)
        system.add_component(name, _resolve(base, source), {k: value for k, (value, _) in bound.items()})
        _check_bound(system, name, bound)
        for connector in _children(_child(element, "Connectors"), "Connector"):
            kinds[(name, _attribute(connector, "name", where))] = connector.get("kind", "")
    if _children(_child(xml_system, "Elements"), "System"):
        raise SystemDefinitionError(f"{where}: nested ssd:System elements are not supported")

    for name, (value, origin) in _bindings(xml_system, base, where).items():  # system level: "component.variable"
        instance, _, variable = name.partition(".")
        if instance not in system.components or not variable:
            raise SystemDefinitionError(f"{origin}: system parameter '{name}' does not name 'component.variable'")
        system.set_parameter(instance, variable, value)
        _check_bound(system, instance, {variable: (value, origin)})

    for c in _children(_child(xml_system, "Connections"), "Connection"):
        start = (c.get("startElement"), _attribute(c, "startConnector", where))
        end = (c.get("endElement"), _attribute(c, "endConnector", where))
        if not start[0] or not end[0]:
            raise SystemDefinitionError(f"{where}: connection {start} -> {end}: connections to system "
                                        f"connectors are not supported")
        if kinds.get(start) == "input" or kinds.get(end) == "output":
            start, end = end, start
        system.connect(start, end)

    for annotation in _children(_child(xml_system, "Annotations"), "Annotation"):
        if annotation.get("type") != POWER_BOND_ANNOTATION:
            continue
        for bonds in _children(annotation, "PowerBonds"):
            for bond in _children(bonds, "Bond"):
                name = _attribute(bond, "name", where)
                effort, flow = _child(bond, "Effort"), _child(bond, "Flow")
                if effort is None or flow is None:
                    raise SystemDefinitionError(f"{where}: power bond '{name}' needs <Effort> and <Flow>")
                system.bond_from_outputs(name, tuple(_attribute(effort, a, where) for a in ("element", "connector")),
                                         tuple(_attribute(flow, a, where) for a in ("element", "connector")))
    _log.debug("read %s: %s", where, system)
    return system


# ---------------------------------------------------------------------------------------------- writing
def xml_bytes(root: Element) -> bytes:
    """``root`` as indented UTF-8 XML with a declaration."""
    ElementTree.indent(root)
    return ElementTree.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def _typed(parent: Element, tag_prefix: str, value: ParameterValue, unit: str | None = None) -> Element:
    """``<prefix:Real value= unit=>`` / ``Integer`` / ``Boolean`` / ``String`` child carrying ``value``."""
    if isinstance(value, bool):
        return SubElement(parent, f"{tag_prefix}Boolean", value=str(value).lower())
    if isinstance(value, int):
        return SubElement(parent, f"{tag_prefix}Integer", value=str(value))
    if isinstance(value, str):
        return SubElement(parent, f"{tag_prefix}String", value=value)
    element = SubElement(parent, f"{tag_prefix}Real", value=repr(float(value)))
    if unit:
        element.set("unit", unit)
    return element


def _unit_definitions(parent: Element, tag: str, units: Mapping[str, object]) -> None:
    """``<ssc:Unit name><ssc:BaseUnit .../></ssc:Unit>`` per unit, from fmpy ``Unit`` definitions."""
    unit_list = SubElement(parent, tag)
    for name, definition in sorted(units.items()):
        unit = SubElement(unit_list, f"{{{SSC_NS}}}Unit", name=name)
        base = getattr(definition, "baseUnit", None)
        exponents = {k: str(getattr(base, k)) for k in _BASE_UNITS if base is not None and getattr(base, k)}
        SubElement(unit, f"{{{SSC_NS}}}BaseUnit", exponents)


def _register_namespaces() -> None:
    for prefix, ns in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS), ("sr", BONDS_NS), ("osp", OSP_SSP_NS), ("oms", OMS_NS)):
        ElementTree.register_namespace(prefix, ns)


def write_ssv(values: Mapping[str, ParameterValue], name: str, units: Mapping[str, str] | None = None,
              definitions: Mapping[str, object] | None = None) -> bytes:
    """An SSV 1.0 ``ParameterSet`` named ``name`` of ``values`` (variable -> value); ``units`` gives a Real's
    unit by variable, ``definitions`` the fmpy ``Unit`` of each unit name (for ``<ssv:Units>``)."""
    _register_namespaces()
    units = units or {}
    root = Element(f"{{{SSV_NS}}}ParameterSet", version="1.0", name=name)
    parameters = SubElement(root, f"{{{SSV_NS}}}Parameters")
    for variable, value in values.items():
        _typed(SubElement(parameters, f"{{{SSV_NS}}}Parameter", name=variable), f"{{{SSV_NS}}}", value,
               units.get(variable))
    used = {units[v] for v in values if v in units and not isinstance(values[v], (bool, int, str))}
    if used and definitions is not None:
        _unit_definitions(root, f"{{{SSV_NS}}}Units", {u: definitions.get(u) for u in used})
    return xml_bytes(root)


_CONNECTOR_KINDS = ("input", "output", "parameter", "calculatedParameter")


def _ssd(system: System, description: str) -> tuple[bytes, dict[str, bytes]]:
    """``SystemStructure.ssd`` of ``system`` and the ``.ssv`` files it binds (archive path -> bytes)."""
    _register_namespaces()
    d, c = f"{{{SSD_NS}}}", f"{{{SSC_NS}}}"
    root = Element(f"{d}SystemStructureDescription", version="1.0", name=system.name)
    xml_system = SubElement(root, f"{d}System", name=system.name, description=description)
    elements = SubElement(xml_system, f"{d}Elements")
    parameter_sets: dict[str, bytes] = {}
    all_units: dict[str, object] = {}
    for name, component in system.components.items():
        md = system.model_description(name)
        definitions = {u.name: u for u in (md.unitDefinitions or [])}
        all_units.update(definitions)
        element = SubElement(elements, f"{d}Component", name=name, type="application/x-fmu-sharedlibrary",
                             source=f"resources/{component.fmu.name}")
        connectors = SubElement(element, f"{d}Connectors")
        units = {}
        for v in md.modelVariables:
            if v.causality in _CONNECTOR_KINDS:
                connector = SubElement(connectors, f"{d}Connector", name=v.name, kind=v.causality)
                typed = SubElement(connector, f"{c}{v.type}")
                if v.type == "Real" and v.unit:
                    typed.set("unit", v.unit)
                    units[v.name] = v.unit
        if component.parameters:
            ssv = f"resources/{name}.ssv"
            parameter_sets[ssv] = write_ssv(component.parameters, name, units, definitions)
            bindings = SubElement(element, f"{d}ParameterBindings")
            SubElement(bindings, f"{d}ParameterBinding", source=ssv)
    connections = SubElement(xml_system, f"{d}Connections")
    for connection in system.connections:
        SubElement(connections, f"{d}Connection", startElement=connection.source.instance,
                   startConnector=connection.source.variable, endElement=connection.target.instance,
                   endConnector=connection.target.variable)
    experiment = system.experiment or DefaultExperiment()
    annotations = SubElement(xml_system, f"{d}Annotations")
    if experiment.step_size is not None:     # OMSimulator's master and step, first: its CLI reads only that one
        oms = SubElement(SubElement(annotations, f"{c}Annotation", type=OMS_ANNOTATION), f"{{{OMS_NS}}}Annotations")
        SubElement(SubElement(oms, f"{{{OMS_NS}}}SimulationInformation"), f"{{{OMS_NS}}}FixedStepMaster",
                   description="oms-ma", stepSize=repr(float(experiment.step_size)))
    if system.bonds:
        annotation = SubElement(annotations, f"{c}Annotation", type=POWER_BOND_ANNOTATION)
        bonds = SubElement(annotation, f"{{{BONDS_NS}}}PowerBonds")
        for bond in system.bonds.values():
            element = SubElement(bonds, f"{{{BONDS_NS}}}Bond", name=bond.name)
            SubElement(element, f"{{{BONDS_NS}}}Effort", element=bond.effort.source.instance,
                       connector=bond.effort.source.variable)
            SubElement(element, f"{{{BONDS_NS}}}Flow", element=bond.flow.source.instance,
                       connector=bond.flow.source.variable)
    if not len(annotations):
        xml_system.remove(annotations)
    _unit_definitions(root, f"{d}Units", all_units)
    attributes = {"startTime": repr(float(experiment.start_time))}
    if experiment.stop_time is not None:
        attributes["stopTime"] = repr(float(experiment.stop_time))
    xml_experiment = SubElement(root, f"{d}DefaultExperiment", attributes)
    if experiment.step_size is not None:     # libcosim's SSP loader needs the base step from this annotation
        osp = SubElement(SubElement(xml_experiment, f"{d}Annotations"), f"{c}Annotation",
                         type="com.opensimulationplatform")
        SubElement(SubElement(osp, f"{{{OSP_SSP_NS}}}Algorithm"), f"{{{OSP_SSP_NS}}}FixedStepAlgorithm",
                   baseStepSize=repr(float(experiment.step_size)))
    return xml_bytes(root), parameter_sets


def write_ssp(system: System, path: str | Path, description: str = "") -> Path:
    """Write ``system`` as an SSP 1.0 archive at ``path`` and return the path.

    The archive holds ``SystemStructure.ssd`` (components with every connector, connections, the power
    bonds as the ``org.softroll.powerbonds`` annotation, OMSimulator's fixed-step master annotation first, unit
    definitions, the default experiment with libcosim's base-step annotation), the FMUs under ``resources/`` and, for each component with parameter
    values, ``resources/<component>.ssv`` bound on that component. Components may share an FMU file; two
    different files may not share a name.
    """
    path = Path(path)
    files = {}
    for component in system.components.values():        # one archive entry per FMU file
        if files.setdefault(component.fmu.name, component.fmu.resolve()) != component.fmu.resolve():
            raise SystemDefinitionError(f"write_ssp: two different FMU files are named {component.fmu.name}")
    ssd, parameter_sets = _ssd(system, description)
    part = path.with_name(path.name + ".part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("SystemStructure.ssd", ssd)
        for name, data in parameter_sets.items():
            archive.writestr(name, data)
        for name, fmu in files.items():
            archive.write(fmu, f"resources/{name}")
    part.replace(path)
    return path
