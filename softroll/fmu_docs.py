"""Each FMU's ``documentation/index.html`` (FMI 2.0's place for it), written from its model description.

The page gives the ports (OSP-IS groups of the FMU registry), every input, output and parameter with its
unit, start value and description, the allowed range of the parameters, the requirements of the embedded
Python, and how to run the FMU.
"""
from __future__ import annotations

import html
import sys
from importlib import metadata

from fmpy.model_description import ModelDescription

from softroll.cosim import VariableGroup

from .fmus import FmuSpec

__all__ = ["documentation_html"]

_CAUSALITIES = (("input", "Inputs"), ("output", "Outputs"), ("parameter", "Parameters"))


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def _port_rows(group: VariableGroup) -> str:
    cells = " ".join(f"{html.escape(g.type)} <code>{html.escape(', '.join(g.variables))}</code>" for g in group.groups)
    return f"<tr><td><code>{html.escape(group.name)}</code></td><td>{html.escape(group.type)}</td><td>{cells}</td></tr>"


def _variable_rows(md: ModelDescription, causality: str) -> str:
    rows = []
    for v in md.modelVariables:
        if v.causality != causality:
            continue
        start = "calculated" if v.start is None else html.escape(str(v.start))
        rows.append(f"<tr><td><code>{html.escape(v.name)}</code></td><td>{html.escape(v.type)}</td>"
                    f"<td>{html.escape(v.unit or '')}</td><td>{start}</td>"
                    f"<td>{html.escape(v.description or '')}</td></tr>")
    return "\n".join(rows)


def documentation_html(spec: FmuSpec, md: ModelDescription, ranges: dict[str, str] | None = None) -> bytes:
    """The documentation page of the FMU ``spec`` with model description ``md``; ``ranges`` maps a parameter
    to the text of its allowed range."""
    ranges = ranges or {}
    python = "%d.%d" % sys.version_info[:2]
    sections = []
    for causality, title in _CAUSALITIES:
        sections.append(f"<h2>{title}</h2>\n<table><tr><th>name</th><th>type</th><th>unit</th><th>start</th>"
                        f"<th>description</th></tr>\n{_variable_rows(md, causality)}\n</table>")
    range_rows = "\n".join(f"<tr><td><code>{html.escape(k)}</code></td><td>{html.escape(v)}</td></tr>"
                           for k, v in ranges.items())
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(spec.model)}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}}code{{font-size:90%}}</style>
</head><body>
<h1>{html.escape(spec.model)}.fmu</h1>
<p>{html.escape(md.description or '')}</p>
<p>FMI 2.0 co-simulation FMU of softroll (instance <code>{spec.instance}</code> in
its system <code>SoftContactRolling</code>), after Narwal &amp; Gupta, <i>Evaluation of Dynamics of Soft Contact
Rolling using Multibond Graph Approach</i>. Every parameter and input starts at its Case 2 value. Units are SI.</p>
<h2>Power ports</h2>
<p>Bond-graph ports: effort &times; flow is the power on the bond (force &times; velocity, torque &times; angular
velocity). Quasi-ports carry the displacements.</p>
<table><tr><th>port</th><th>OSP-IS type</th><th>groups</th></tr>
{chr(10).join(_port_rows(g) for g in spec.ports)}
</table>
{chr(10).join(sections)}
<h2>Allowed parameter ranges</h2>
<p>A value outside its range is refused at initialisation with a message in the FMI log naming the parameter.</p>
<table><tr><th>parameter</th><th>allowed</th></tr>
{range_rows}
</table>
<h2>Requirements</h2>
<p>The FMU runs its model in Python: CPython {python} (a shared libpython) with numpy {_version('numpy')} and
scipy {_version('scipy')}, as on the machine that built it (recorded in
<code>resources/softroll_python.txt</code>; override with <code>SOFTROLL_LIBPYTHON</code>,
<code>SOFTROLL_PYTHONHOME</code>, <code>SOFTROLL_PYTHONPATH</code>). Its linux64 binary is softroll's native
loader: a C host needs no <code>LD_PRELOAD</code>, <code>PYTHONHOME</code> or <code>PYTHONPATH</code>.</p>
<h2>How to run it</h2>
<pre>fmpy validate {spec.model}.fmu
python -c "import fmpy; fmpy.dump('{spec.model}.fmu')"
softroll roll --engine cosim          # the three FMUs co-simulated against the monolithic reference</pre>
<p>Recommended communication step: {md.defaultExperiment.stepSize} s (the DefaultExperiment).</p>
</body></html>
"""
    return page.encode("utf-8")
