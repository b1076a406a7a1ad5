"""Read and write OSP-IS files (libcosim's format): ``OspSystemStructure.xml`` as a
:class:`~cosim.system.System`, and each FMU's ``OspModelDescription.xml`` as its variable groups.

Read like libcosim does: ``<Simulator name source>`` with ``<InitialValues>``, ``<VariableConnection>``
(two variables, oriented output -> input by their causality) and ``<VariableGroupConnection>`` (two variable
groups of the simulators' ``<modelName>_OspModelDescription.xml``, looked up next to the FMU, then next to the
configuration file; nested groups are paired in order, then their variables in order, each pair oriented
by causality). A group connection between two *ports* — groups holding one effort group (Force, Torque,
Voltage, Pressure) and one flow group (LinearVelocity, AngularVelocity, Current, VolumeFlowRate) — also
declares power bonds, one per vector component, named by the connection's ``powerBond`` attribute, else
by the group name when both ends share it, else ``simA.groupA-simB.groupB`` (``[i]`` appended for vector
ports). Two ``<VariableConnection>`` with the same ``powerBond`` attribute also form a bond (effort and flow
told apart by their units). A missing or malformed attribute or value is a SystemDefinitionError naming the
file, the element and the attribute; so are experiment values out of range (``<StartTime>`` or ``<EndTime>``
not finite, the end not after the start, ``<BaseStepSize>`` not > 0 and finite), variable groups nested deeper
than MAX_GROUP_DEPTH, and an initial value that its FMU's variable does not take (``System.check_parameter``).
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence
from xml.etree import ElementTree
from xml.etree.ElementTree import Element, SubElement

from .ssp import (_attribute, _child, _children, _describe, _experiment, _in_file, _local, _number, _parse,
                  _resolve, _typed, _value, xml_bytes)
from .system import Connection, DefaultExperiment, System, SystemDefinitionError, VariableRef, bond_role

__all__ = ["EFFORT_GROUPS", "FLOW_GROUPS", "MAX_GROUP_DEPTH", "GroupConnection", "VariableGroup", "port", "read_osp",
           "read_osp_model_description", "write_osp", "write_osp_model_description"]

_log = logging.getLogger("cosim.osp")
EFFORT_GROUPS = frozenset({"Force", "Torque", "Voltage", "Pressure"})
FLOW_GROUPS = frozenset({"LinearVelocity", "AngularVelocity", "Current", "VolumeFlowRate"})
#: the deepest nesting of variable groups read (a port nests two levels): deeper is refused as it is read, so
#: that the recursive walks of the groups (find, pairing, writing) stay far from Python's recursion limit
MAX_GROUP_DEPTH = 64
OSP_MD_NS = "https://open-simulation-platform.com/OspModelDescription/1.0.0"
OSP_SS_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
#: OSP-IS port and quasi-port types: (effort group, flow or displacement group, name suffixes)
PORT_TYPES = {
    "LinearMechanicalPort": ("Force", "LinearVelocity", "force", "velocity"),
    "AngularMechanicalPort": ("Torque", "AngularVelocity", "torque", "velocity"),
    "LinearMechanicalQuasiPort": ("Force", "LinearDisplacement", "force", "displacement"),
    "AngularMechanicalQuasiPort": ("Torque", "AngularDisplacement", "torque", "displacement"),
}


@dataclass
class VariableGroup:
    """An OSP-IS variable group: ``type`` (element tag), ``name``, its variables and nested groups."""

    type: str
    name: str
    variables: list[str] = field(default_factory=list)
    groups: list["VariableGroup"] = field(default_factory=list)

    def find(self, name: str) -> "VariableGroup | None":
        """This group or a nested one named ``name``."""
        if self.name == name:
            return self
        for g in self.groups:
            found = g.find(name)
            if found is not None:
                return found
        return None


def port(kind: str, name: str, effort: Sequence[str], flow: Sequence[str]) -> VariableGroup:
    """An OSP-IS port or quasi-port ``kind`` (a key of PORT_TYPES) named ``name``: an effort group
    ``<name>_force``/``_torque`` of the ``effort`` variables and a flow or displacement group of ``flow``."""
    if kind not in PORT_TYPES:
        raise ValueError(f"port kind must be one of {', '.join(PORT_TYPES)}, got {kind!r}")
    effort_type, flow_type, effort_suffix, flow_suffix = PORT_TYPES[kind]
    return VariableGroup(kind, name, groups=[VariableGroup(effort_type, f"{name}_{effort_suffix}", list(effort)),
                                             VariableGroup(flow_type, f"{name}_{flow_suffix}", list(flow))])


def _group(element, where, depth: int = 1) -> VariableGroup:
    """The variable group of ``element`` (at nesting ``depth``) of the file ``where``."""
    if depth > MAX_GROUP_DEPTH:
        raise SystemDefinitionError(f"{where}: variable groups nested deeper than {MAX_GROUP_DEPTH} levels "
                                    f"(at {_describe(element)})")
    group = VariableGroup(_local(element.tag), _attribute(element, "name", where))
    for child in element:
        if _local(child.tag) == "Variable":
            group.variables.append(child.get("ref") or child.get("name") or _attribute(child, "ref", where))
        elif isinstance(child.tag, str):
            group.groups.append(_group(child, where, depth + 1))
    return group


def read_osp_model_description(path: str | Path) -> list[VariableGroup]:
    """Top-level variable groups of an ``OspModelDescription.xml``."""
    groups = _child(_parse(Path(path)), "VariableGroups")
    return [] if groups is None else [_group(g, path) for g in groups if isinstance(g.tag, str)]


def _group_element(group: VariableGroup) -> Element:
    element = Element(group.type, name=group.name)
    element.extend(_group_element(g) for g in group.groups)
    for variable in group.variables:
        SubElement(element, "Variable", ref=variable)
    return element


def write_osp_model_description(groups: Sequence[VariableGroup]) -> bytes:
    """``OspModelDescription.xml`` (OSP-IS 1.0) holding ``groups``; :func:`read_osp_model_description` reads
    it back."""
    root = Element("OspModelDescription", xmlns=OSP_MD_NS, version="1.0")
    SubElement(root, "VariableGroups").extend(_group_element(g) for g in groups)
    return xml_bytes(root)


def _find_group(groups: list[VariableGroup], name: str, simulator: str) -> VariableGroup:
    for g in groups:
        found = g.find(name)
        if found is not None:
            return found
    raise SystemDefinitionError(f"simulator '{simulator}' has no variable group '{name}'")


def _oriented(system: System, a: VariableRef, b: VariableRef) -> Connection:
    causality = system.variable(a).causality
    if causality in ("output", "calculatedParameter"):
        return system.connect(a, b)
    return system.connect(b, a)


def _connect_groups(system: System, sim_a: str, ga: VariableGroup, sim_b: str, gb: VariableGroup,
                    pairs: list) -> None:
    """Connect two groups as libcosim does; append (type, [connections]) per leaf group pair to ``pairs``."""
    where = f"variable group connection {sim_a}.{ga.name} - {sim_b}.{gb.name}"
    if ga.type != gb.type:
        raise SystemDefinitionError(f"{where}: different group types {ga.type} and {gb.type}")
    if len(ga.groups) != len(gb.groups) or len(ga.variables) != len(gb.variables):
        raise SystemDefinitionError(f"{where}: the groups have different sizes")
    for sub_a, sub_b in zip(ga.groups, gb.groups):
        _connect_groups(system, sim_a, sub_a, sim_b, sub_b, pairs)
    connections = [_oriented(system, VariableRef(sim_a, va), VariableRef(sim_b, vb))
                   for va, vb in zip(ga.variables, gb.variables)]
    pairs.append((ga.type, connections))


def _declare_bonds(system: System, base_name: str, pairs: list) -> None:
    efforts = [c for t, c in pairs if t in EFFORT_GROUPS]
    flows = [c for t, c in pairs if t in FLOW_GROUPS]
    if len(efforts) != 1 or len(flows) != 1 or len(efforts[0]) != len(flows[0]):
        return  # not a port (e.g. a quasi-port or a generic group): plain connections only
    n = len(efforts[0])
    for i, (e, f) in enumerate(zip(efforts[0], flows[0])):
        name = base_name if n == 1 else f"{base_name}[{i}]"
        system.add_bond(name, (e.source, e.target), (f.source, f.target))


def _bond_from_pair(system: System, name: str, pair: list[Connection]) -> None:
    """Two VariableConnections with the same ``powerBond`` attribute: tell effort from flow by unit."""
    if len(pair) != 2:
        raise SystemDefinitionError(f"power bond '{name}': needs exactly two VariableConnections, got {len(pair)}")
    roles = [bond_role(system.model_description(c.source.instance), system.variable(c.source))[0] for c in pair]
    if roles.count("effort") == 1:
        effort = pair[roles.index("effort")]
    elif roles.count("flow") == 1:
        effort = pair[1 - roles.index("flow")]
    else:
        raise SystemDefinitionError(f"power bond '{name}': cannot tell effort from flow by the units of "
                                    f"{pair[0].source} and {pair[1].source}")
    flow = pair[1] if effort is pair[0] else pair[0]
    system.add_bond(name, (effort.source, effort.target), (flow.source, flow.target))


def _osp_description(system: System, simulator: str, config_dir: Path) -> list[VariableGroup]:
    fmu = system.components[simulator].fmu
    file_name = f"{system.model_description(simulator).modelName}_OspModelDescription.xml"
    for folder in (fmu.parent, config_dir):
        if (folder / file_name).is_file():
            return read_osp_model_description(folder / file_name)
    raise SystemDefinitionError(f"simulator '{simulator}': {file_name} found neither in {fmu.parent} "
                                f"nor in {config_dir}")


def read_osp(path: str | Path) -> System:
    """Read ``OspSystemStructure.xml`` (or a directory holding it) into a System (not yet validated).

    The model descriptions of the FMUs are read to orient connections by causality.
    ``StartTime``, ``EndTime`` and ``BaseStepSize`` [s] go to ``System.experiment``.
    """
    path = Path(path)
    config = path / "OspSystemStructure.xml" if path.is_dir() else path
    with _in_file(config):
        return _read_osp(config)


def _read_osp(config: Path) -> System:
    root = _parse(config)
    if _local(root.tag) != "OspSystemStructure":
        raise SystemDefinitionError(f"{config} is not an OspSystemStructure file (root <{_local(root.tag)}>)")
    base = config.parent
    system = System(config.parent.name or "osp")

    def number(tag: str) -> float | None:
        element = _child(root, tag)
        if element is None or not (element.text or "").strip():
            return None
        try:
            return float(element.text)
        except ValueError:
            raise SystemDefinitionError(f"{config}: <{tag}> {element.text.strip()!r} is not a number") from None

    system.experiment = _experiment(config, number("StartTime") or 0.0, number("EndTime"), number("BaseStepSize"),
                                    ("<StartTime>", "<EndTime>", "<BaseStepSize>"))
    algorithm = _child(root, "Algorithm")
    if algorithm is not None:
        _log.info("%s requests algorithm %r; the master's configuration decides", config, algorithm.text)

    for sim in _children(_child(root, "Simulators"), "Simulator"):
        name, source = _attribute(sim, "name", config), _attribute(sim, "source", config)
        values = {}
        for iv in _children(_child(sim, "InitialValues"), "InitialValue"):
            variable = _attribute(iv, "variable", config)
            typed = [c for c in iv if isinstance(c.tag, str)]
            if not typed:
                raise SystemDefinitionError(f"{config}: simulator '{name}': initial value '{variable}' is empty")
            values[variable] = _value(typed[0], config)
        step = _number(sim, "stepSize", config)
        if step is not None and system.experiment.step_size is not None and step != system.experiment.step_size:
            _log.warning("simulator '%s': own stepSize (decimation) is ignored; all use the master's step", name)
        system.add_component(name, _resolve(base, source), values)
        for variable, value in values.items():
            system.check_parameter(name, variable, value)

    connections = _child(root, "Connections")
    bonded: dict[str, list[Connection]] = {}
    for c in _children(connections, "VariableConnection"):
        a, b = (_children(c, "Variable") + [None, None])[:2]
        if a is None or b is None:
            raise SystemDefinitionError(f"{config}: VariableConnection needs two <Variable> elements")
        a, b = (VariableRef(_attribute(v, "simulator", config), _attribute(v, "name", config)) for v in (a, b))
        connection = _oriented(system, a, b)
        if c.get("powerBond"):
            bonded.setdefault(c.get("powerBond"), []).append(connection)
    for name, pair in bonded.items():
        _bond_from_pair(system, name, pair)
    descriptions: dict[str, list[VariableGroup]] = {}
    for c in _children(connections, "VariableGroupConnection"):
        a, b = (_children(c, "VariableGroup") + [None, None])[:2]
        if a is None or b is None:
            raise SystemDefinitionError(f"{config}: VariableGroupConnection needs two <VariableGroup> elements")
        groups = []
        for end in (a, b):
            sim, group = _attribute(end, "simulator", config), _attribute(end, "name", config)
            if sim not in system.components:
                raise SystemDefinitionError(f"{config}: {_describe(end)} names the unknown simulator '{sim}'")
            if sim not in descriptions:
                descriptions[sim] = _osp_description(system, sim, base)
            groups.append(_find_group(descriptions[sim], group, sim))
        pairs: list = []
        _connect_groups(system, a.get("simulator"), groups[0], b.get("simulator"), groups[1], pairs)
        name = c.get("powerBond") or (a.get("name") if a.get("name") == b.get("name") else
                                      f"{a.get('simulator')}.{a.get('name')}-{b.get('simulator')}.{b.get('name')}")
        _declare_bonds(system, name, pairs)
    for unsupported in ("SignalConnection", "SignalGroupConnection"):
        if _children(connections, unsupported):
            raise SystemDefinitionError(f"{config}: {unsupported} (OSP functions) is not supported")
    functions = _child(root, "Functions")
    if functions is not None and len(functions):
        raise SystemDefinitionError(f"{config}: OSP functions are not supported")
    _log.debug("read %s: %s", config, system)
    return system


@dataclass(frozen=True)
class GroupConnection:
    """A ``VariableGroupConnection`` between group ``group_a`` of simulator ``a`` and ``group_b`` of ``b``."""

    a: str
    group_a: str
    b: str
    group_b: str


def _leaf_pairs(ga: VariableGroup, gb: VariableGroup):
    """(variable of a, variable of b) for every variable pair a group connection makes, as libcosim pairs them."""
    for sub_a, sub_b in zip(ga.groups, gb.groups):
        yield from _leaf_pairs(sub_a, sub_b)
    yield from zip(ga.variables, gb.variables)


def write_osp(system: System, path: str | Path, groups: Mapping[str, Sequence[VariableGroup]] | None = None,
              group_connections: Sequence[GroupConnection] = (), algorithm: str = "fixedStep",
              comment: str | None = None) -> Path:
    """Write ``system`` as ``OspSystemStructure.xml`` at ``path`` and return the path.

    Simulators carry their component's parameter values as ``InitialValues`` and an FMU source relative to
    the file; ``system.experiment`` gives StartTime, EndTime and BaseStepSize [s]. Each of
    ``group_connections`` (groups of ``groups[simulator]``, the FMUs' OSP model descriptions) is written as
    a ``VariableGroupConnection``; every system connection that they do not make is written as a plain
    ``VariableConnection``. ``comment`` goes at the top of ``<Connections>``.
    """
    path = Path(path)
    groups = groups or {}
    ElementTree.register_namespace("", OSP_SS_NS)
    o = f"{{{OSP_SS_NS}}}"
    root = Element(f"{o}OspSystemStructure", version="0.1")
    experiment = system.experiment or DefaultExperiment()
    SubElement(root, f"{o}StartTime").text = repr(float(experiment.start_time))
    if experiment.stop_time is not None:
        SubElement(root, f"{o}EndTime").text = repr(float(experiment.stop_time))
    if experiment.step_size is not None:
        SubElement(root, f"{o}BaseStepSize").text = repr(float(experiment.step_size))
    SubElement(root, f"{o}Algorithm").text = algorithm
    simulators = SubElement(root, f"{o}Simulators")
    for name, component in system.components.items():
        source = Path(os.path.relpath(component.fmu.resolve(), path.resolve().parent)).as_posix()
        simulator = SubElement(simulators, f"{o}Simulator", name=name, source=source)
        initial = SubElement(simulator, f"{o}InitialValues")
        for variable, value in component.parameters.items():
            _typed(SubElement(initial, f"{o}InitialValue", variable=variable), o, value)
    connections = SubElement(root, f"{o}Connections")
    if comment:
        connections.append(ElementTree.Comment(f" {comment} "))
    covered = set()
    for gc in group_connections:
        ga = _find_group(list(groups.get(gc.a, ())), gc.group_a, gc.a)
        gb = _find_group(list(groups.get(gc.b, ())), gc.group_b, gc.b)
        for va, vb in _leaf_pairs(ga, gb):
            covered |= {(VariableRef(gc.a, va), VariableRef(gc.b, vb)), (VariableRef(gc.b, vb), VariableRef(gc.a, va))}
        element = SubElement(connections, f"{o}VariableGroupConnection")
        SubElement(element, f"{o}VariableGroup", simulator=gc.a, name=gc.group_a)
        SubElement(element, f"{o}VariableGroup", simulator=gc.b, name=gc.group_b)
    for c in system.connections:
        if (c.source, c.target) not in covered:
            element = SubElement(connections, f"{o}VariableConnection")
            SubElement(element, f"{o}Variable", simulator=c.source.instance, name=c.source.variable)
            SubElement(element, f"{o}Variable", simulator=c.target.instance, name=c.target.variable)
    part = path.with_name(path.name + ".part")
    part.write_bytes(xml_bytes(root))
    part.replace(path)
    return path
