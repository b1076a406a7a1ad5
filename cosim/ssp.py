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
          <sr:Effort element="layer" connector="contact.F_x"/>   <!-- element that OUTPUTS the effort -->
          <sr:Flow element="disc" connector="contact.v_x"/>      <!-- element that OUTPUTS the flow -->
        </sr:Bond>
      </sr:PowerBonds>
    </ssc:Annotation>

Namespaces are matched by local name, so files with or without namespace prefixes are read alike.
The writer binds each component's parameter values on the component itself (``resources/<name>.ssv``):
that is where libcosim, ecos and fmpy look for them.
"""
from __future__ import annotations

import logging
import tempfile
import zipfile
from pathlib import Path
from typing import Mapping
from urllib.parse import unquote, urlparse
from xml.etree import ElementTree
from xml.etree.ElementTree import Element, SubElement

from .system import DefaultExperiment, ParameterValue, System, SystemDefinitionError

__all__ = ["POWER_BOND_ANNOTATION", "read_ssp", "read_ssv", "write_ssp", "write_ssv"]

_log = logging.getLogger("cosim.ssp")
POWER_BOND_ANNOTATION = "org.softroll.powerbonds"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
BONDS_NS = "urn:softroll:powerbonds:1"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _children(element, name: str) -> list:
    return [c for c in element if _local(c.tag) == name] if element is not None else []


def _child(element, name: str):
    found = _children(element, name)
    return found[0] if found else None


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


def _value(element) -> ParameterValue:
    kind, value = _local(element.tag), element.get("value")
    if value is None:
        raise SystemDefinitionError(f"parameter value element <{kind}> has no 'value' attribute")
    if kind == "Real":
        return float(value)
    if kind in ("Integer", "Enumeration"):
        return int(value)
    if kind == "Boolean":
        return value.strip().lower() in ("true", "1")
    if kind == "String":
        return value
    raise SystemDefinitionError(f"unsupported parameter type <{kind}>")


def _parameter_set(parameter_set) -> dict[str, ParameterValue]:
    values = {}
    for p in _children(_child(parameter_set, "Parameters"), "Parameter"):
        typed = [c for c in p if _local(c.tag) in ("Real", "Integer", "Boolean", "String", "Enumeration")]
        if not typed:
            raise SystemDefinitionError(f"parameter '{p.get('name')}' has no value")
        values[p.get("name")] = _value(typed[0])
    return values


def read_ssv(path: str | Path) -> dict[str, ParameterValue]:
    """Parameter values (name -> value) of an SSV ``ssv:ParameterSet`` file."""
    root = _parse(Path(path))
    if _local(root.tag) != "ParameterSet":
        raise SystemDefinitionError(f"{path} is not an SSV file (root <{_local(root.tag)}>)")
    return _parameter_set(root)


def _bindings(element, base: Path) -> dict[str, ParameterValue]:
    values: dict[str, ParameterValue] = {}
    for binding in _children(_child(element, "ParameterBindings"), "ParameterBinding"):
        if _child(binding, "ParameterMapping") is not None:
            raise SystemDefinitionError("ssd:ParameterMapping is not supported")
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        if source:
            found = read_ssv(_resolve(base, source))
        else:
            inline = _child(binding, "ParameterValues")
            found = _parameter_set(_child(inline, "ParameterSet")) if inline is not None else {}
        for name, value in found.items():
            values[name[len(prefix):] if prefix and name.startswith(prefix) else name] = value
    return values


def read_ssp(path: str | Path, extract_dir: str | Path | None = None) -> System:
    """Read a system from an SSP archive (``.ssp``) or a system structure description (``.ssd``).

    Parameters
    ----------
    path : str | Path — ``.ssp`` zip (its ``SystemStructure.ssd`` is read) or ``.ssd`` file
    extract_dir : str | Path | None — where a ``.ssp`` is unpacked (a new temporary directory if None;
        the FMUs are referenced there, so it must outlive the simulation)

    Returns
    -------
    System — components, connections, power bonds and the default experiment; not yet validated.
    """
    path = Path(path)
    if zipfile.is_zipfile(path):
        base = Path(extract_dir) if extract_dir else Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
        with zipfile.ZipFile(path) as archive:
            archive.extractall(base)
        ssd = base / "SystemStructure.ssd"
    else:
        base, ssd = path.parent, path
    root = _parse(ssd)
    if _local(root.tag) != "SystemStructureDescription":
        raise SystemDefinitionError(f"{ssd} is not an SSD file (root <{_local(root.tag)}>)")
    xml_system = _child(root, "System")
    if xml_system is None:
        raise SystemDefinitionError(f"{ssd} has no <ssd:System>")
    system = System(xml_system.get("name") or root.get("name") or ssd.stem)

    experiment = _child(root, "DefaultExperiment")
    if experiment is not None:
        stop = experiment.get("stopTime")
        fixed = [f for a in _children(_child(experiment, "Annotations"), "Annotation")
                 for alg in _children(a, "Algorithm") for f in _children(alg, "FixedStepAlgorithm")]
        step = fixed[0].get("baseStepSize") if fixed else None
        system.experiment = DefaultExperiment(float(experiment.get("startTime", 0.0)),
                                              float(stop) if stop is not None else None,
                                              float(step) if step is not None else None)

    kinds: dict[tuple[str, str], str] = {}
    for element in _children(_child(xml_system, "Elements"), "Component"):
        name, source = element.get("name"), element.get("source")
        kind = element.get("type", "application/x-fmu-sharedlibrary")
        if kind != "application/x-fmu-sharedlibrary":
            raise SystemDefinitionError(f"component '{name}': type {kind!r} is not supported (FMUs only)")
        system.add_component(name, _resolve(base, source), _bindings(element, base))
        for connector in _children(_child(element, "Connectors"), "Connector"):
            kinds[(name, connector.get("name"))] = connector.get("kind", "")
    if _children(_child(xml_system, "Elements"), "System"):
        raise SystemDefinitionError("nested ssd:System elements are not supported")

    for name, value in _bindings(xml_system, base).items():  # system level: "component.variable"
        instance, _, variable = name.partition(".")
        if instance not in system.components or not variable:
            raise SystemDefinitionError(f"system parameter '{name}' does not name 'component.variable'")
        system.set_parameter(instance, variable, value)

    for c in _children(_child(xml_system, "Connections"), "Connection"):
        start = (c.get("startElement"), c.get("startConnector"))
        end = (c.get("endElement"), c.get("endConnector"))
        if not start[0] or not end[0]:
            raise SystemDefinitionError(f"connection {start} -> {end}: connections to system connectors "
                                        f"are not supported")
        if kinds.get(start) == "input" or kinds.get(end) == "output":
            start, end = end, start
        system.connect(start, end)

    for annotation in _children(_child(xml_system, "Annotations"), "Annotation"):
        if annotation.get("type") != POWER_BOND_ANNOTATION:
            continue
        for bonds in _children(annotation, "PowerBonds"):
            for bond in _children(bonds, "Bond"):
                effort, flow = _child(bond, "Effort"), _child(bond, "Flow")
                if effort is None or flow is None:
                    raise SystemDefinitionError(f"power bond '{bond.get('name')}' needs <Effort> and <Flow>")
                system.bond_from_outputs(bond.get("name"),
                                         (effort.get("element"), effort.get("connector")),
                                         (flow.get("element"), flow.get("connector")))
    _log.debug("read %s: %s", path, system)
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
    for prefix, ns in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS), ("sr", BONDS_NS), ("osp", OSP_SSP_NS)):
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
    if system.bonds:
        annotation = SubElement(SubElement(xml_system, f"{d}Annotations"), f"{c}Annotation",
                                type=POWER_BOND_ANNOTATION)
        bonds = SubElement(annotation, f"{{{BONDS_NS}}}PowerBonds")
        for bond in system.bonds.values():
            element = SubElement(bonds, f"{{{BONDS_NS}}}Bond", name=bond.name)
            SubElement(element, f"{{{BONDS_NS}}}Effort", element=bond.effort.source.instance,
                       connector=bond.effort.source.variable)
            SubElement(element, f"{{{BONDS_NS}}}Flow", element=bond.flow.source.instance,
                       connector=bond.flow.source.variable)
    _unit_definitions(root, f"{d}Units", all_units)
    experiment = system.experiment or DefaultExperiment()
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
    bonds as the ``org.softroll.powerbonds`` annotation, unit definitions, the default experiment with
    libcosim's base-step annotation), the FMUs under ``resources/`` and, for each component with parameter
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
