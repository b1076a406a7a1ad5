"""Read a :class:`~cosim.system.System` from SSP 1.0: a ``.ssp`` archive or a ``SystemStructure.ssd`` file.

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
"""
from __future__ import annotations

import logging
import tempfile
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlparse
from xml.etree import ElementTree

from .system import DefaultExperiment, ParameterValue, System, SystemDefinitionError

__all__ = ["POWER_BOND_ANNOTATION", "read_ssp", "read_ssv"]

_log = logging.getLogger("cosim.ssp")
POWER_BOND_ANNOTATION = "org.softroll.powerbonds"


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
        system.experiment = DefaultExperiment(float(experiment.get("startTime", 0.0)),
                                              float(stop) if stop is not None else None)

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
