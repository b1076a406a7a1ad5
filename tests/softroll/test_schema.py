"""The one parameter schema (``softroll.schema``): every parameter's type, unit, range and doc are written once,
in the parameter dataclasses' fields, and read from there by the command line (its parser and --help), the
studies, the FMUs' variables (type, unit, min, max, description), their documentation and the SSV files."""
from __future__ import annotations

import dataclasses
import math
import re
import xml.etree.ElementTree as ET
import zipfile

import pytest
from fmpy import read_model_description

from softroll.cli import build_parser, main
from softroll.controller import PDGains, RestToRestTrajectory
from softroll.disc import DiscParameters
from softroll.fmu_src.disc_slave import InitialState
from softroll.fmu_src.softlayer_slave import DiscGeometry, InitialEquilibrium, SolverSettings
from softroll.fmus import FMUS
from softroll.scenarios import RollConfig
from softroll.schema import ParameterValueError, Spec, parameter, parse_value, spec_of, specs, validate
from softroll.softlayer import ContactParameters, LayerParameters
from softroll.study import Study, study_cases

#: each FMU instance's parameter dataclasses, with the prefix of their FMI names
FMU_GROUPS = {
    "softlayer": [("layer.", LayerParameters), ("interface.", ContactParameters), ("", DiscGeometry),
              ("initial.", InitialEquilibrium), ("solver.", SolverSettings)],
    "disc": [("", DiscParameters), ("", InitialState)],
    "controller": [("trajectory.", RestToRestTrajectory), ("", PDGains)],
}


def _fmu_specs(instance: str) -> dict[str, Spec]:
    """FMI parameter name -> its schema, for one FMU instance."""
    return {prefix + name: spec for prefix, cls in FMU_GROUPS[instance] for name, spec in specs(cls).items()}


# ---------------------------------------------------------------------------------------------- the schema
@pytest.mark.parametrize("cls", [LayerParameters, ContactParameters, DiscParameters, PDGains, RestToRestTrajectory,
                                 DiscGeometry, InitialEquilibrium, SolverSettings, InitialState])
def test_every_field_of_a_parameter_dataclass_has_its_schema(cls):
    assert {f.name for f in dataclasses.fields(cls)} == set(specs(cls))


def test_roll_config_scalars_have_their_schema():
    assert set(specs(RollConfig)) == {"x0", "travel", "duration", "t_start", "stop_time", "kp", "kd", "step",
                                      "frame_interval"}


@pytest.mark.parametrize("make, message", [
    (lambda: ContactParameters(mu_kinetic=0.9), "mu_kinetic must be >= 0 and <= mu_static = 0.8, got 0.9"),
    (lambda: LayerParameters(nx=2.5), "nx must be an integer >= 1, got 2.5"),
    (lambda: LayerParameters(nx=True), "nx must be an integer >= 1, got True"),
    (lambda: LayerParameters(lumped_mass=1), "lumped_mass must be true or false, got 1"),
    (lambda: LayerParameters(poisson_ratio=0.5), "poisson_ratio must be > -1 and < 0.5, got 0.5"),
    (lambda: DiscParameters(mass=float("nan"), radius=0.05), "mass must be > 0 kg, got nan"),
    (lambda: PDGains(kp="1", kd=0.0), "kp must be >= 0 N/m, got '1'"),
    (lambda: RestToRestTrajectory(0.0, float("inf"), 1.0), r"travel must be a finite number \[m\], got inf"),
])
def test_a_value_out_of_its_range_is_refused_naming_the_parameter_and_the_range(make, message):
    with pytest.raises(ParameterValueError, match=f"^{message}$"):
        make()


def test_a_value_is_printed_rounded_to_its_meaning():
    with pytest.raises(ParameterValueError, match=r"got -0.3$"):        # not -0.30000000000000004
        DiscParameters(mass=-(0.1 + 0.2), radius=0.05)


def test_validate_converts_to_the_declared_type():
    assert type(DiscParameters(mass=5, radius=1).mass) is float
    assert type(LayerParameters(nx=400).nx) is int


def test_a_spec_needs_a_unit_and_a_doc_and_a_bool_no_range():
    with pytest.raises(ValueError, match="needs a unit"):
        parameter(1.0, unit="", doc="x")
    with pytest.raises(ValueError, match="no range"):
        parameter(True, kind=bool, unit="1", doc="x", ge=0)
    with pytest.raises(TypeError, match="kind"):
        parameter("a", kind=str, unit="1", doc="x")


def test_fmi_bounds_are_inclusive_and_at_most_is_left_to_the_check():
    spec = spec_of(ContactParameters, "mu_kinetic")
    assert (spec.minimum, spec.maximum) == (0.0, None)
    poisson = spec_of(LayerParameters, "poisson_ratio")
    assert (poisson.minimum, poisson.maximum) == (-1.0, 0.5)
    with pytest.raises(KeyError, match="no parameter 'nope'"):
        spec_of(LayerParameters, "nope")


def test_a_dataclass_of_the_schema_validates_itself():
    @dataclasses.dataclass(frozen=True)
    class Pair:
        low: float = parameter(1.0, unit="m", ge=0, doc="low")
        high: float = parameter(2.0, unit="m", doc="high")
        top: float = parameter(1.5, unit="m", at_most="high", doc="at most high")

        def __post_init__(self):
            validate(self)

    assert Pair().top == 1.5
    with pytest.raises(ParameterValueError, match=r"^top must be <= high = 2 m, got 3$"):
        Pair(top=3.0)


# ---------------------------------------------------------------------------------------------- one parser
@pytest.mark.parametrize("text, value", [("yes", True), ("On", True), ("1", True), ("TRUE", True),
                                         ("no", False), ("off", False), ("0", False), ("False", False)])
def test_one_parser_reads_a_boolean_on_the_command_line_and_in_a_study(text, value, tmp_path):
    spec = spec_of(LayerParameters, "lumped_mass")
    assert parse_value("lumped_mass", spec, text) is value
    args = build_parser().parse_args(["table1", "--set", f"lumped_mass={text}"])
    from softroll.cli import _parse_overrides
    assert _parse_overrides(args.set)["layer"] == {"lumped_mass": value}
    case = study_cases(Study("s", vary={"lumped_mass": (text,)}))[0]
    assert case["lumped_mass"] is value


@pytest.mark.parametrize("name, text, message", [
    ("nx", "abc", "nx must be an integer >= 1, got 'abc'"),
    ("nx", "2.5", "nx must be an integer >= 1, got '2.5'"),
    ("nx", "0", "nx must be an integer >= 1, got 0"),
    ("youngs_modulus", "nan", "youngs_modulus must be > 0 Pa, got nan"),
    ("lumped_mass", "maybe", "lumped_mass must be true or false, got 'maybe'"),
])
def test_one_parser_refuses_alike_on_the_command_line_and_in_a_study(name, text, message):
    args = build_parser().parse_args(["table1", "--set", f"{name}={text}"])
    from softroll.cli import _parse_overrides
    with pytest.raises(ValueError, match=f"^--set {name}: {re.escape(message)}$"):
        _parse_overrides(args.set)
    with pytest.raises(ValueError, match=f"^vary.{name}\\[0\\]: {re.escape(message)}$"):
        study_cases(Study("s", vary={name: (text,)}))


def test_a_study_file_integral_number_is_an_integer():
    assert parse_value("nx", spec_of(LayerParameters, "nx"), 400.0) == 400
    assert type(parse_value("nx", spec_of(LayerParameters, "nx"), 400.0)) is int


def test_help_lists_every_parameter_of_set_with_its_range(capsys):
    with pytest.raises(SystemExit):
        main(["roll", "--help"])
    text = capsys.readouterr().out
    for cls in (LayerParameters, ContactParameters):
        for name, spec in specs(cls).items():
            assert re.search(rf"^  {name} +{re.escape(spec.allowed())}, default ", text, re.M), name


# ---------------------------------------------------------------------------------------------- the FMUs
@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.model)
def test_fmu_parameters_have_the_schemas_type_unit_range_and_doc(fmu_dir, spec):
    md = read_model_description(str(fmu_dir / f"{spec.model}.fmu"))
    published = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    expected = _fmu_specs(spec.instance)
    assert set(published) == set(expected)
    for name, schema in expected.items():
        v = published[name]
        assert v.type == {float: "Real", int: "Integer", bool: "Boolean"}[schema.kind], name
        assert v.description.startswith(schema.doc) and v.description.endswith(f"[{schema.unit}]"), name
        if schema.kind is float:
            assert v.unit == schema.unit, name
        for got, want in ((v.min, schema.minimum), (v.max, schema.maximum)):
            assert (got is None) == (want is None) and (want is None or float(got) == want), (name, got, want)


def test_fmu_documentation_gives_the_schemas_ranges(fmu_dir):
    with zipfile.ZipFile(fmu_dir / "SoftLayer.fmu") as fmu:
        html = fmu.read("documentation/index.html").decode()
    assert "&gt;= 0 and &lt;= interface.mu_static" in html or ">= 0 and <= interface.mu_static" in html
    assert "an integer &gt;= 1" in html or "an integer >= 1" in html


@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.model)
def test_ssv_bindings_have_the_schemas_types_and_units(fmu_dir, spec):
    with zipfile.ZipFile(fmu_dir / "SoftContactRolling.ssp") as ssp:
        root = ET.fromstring(ssp.read(f"resources/{spec.instance}.ssv"))
    expected = _fmu_specs(spec.instance)
    seen = set()
    for element in root.iter():
        if element.tag.endswith("}Parameter"):
            name = element.get("name")
            (typed,) = list(element)
            kind = typed.tag.split("}")[1]
            schema = expected[name]
            assert kind == {float: "Real", int: "Integer", bool: "Boolean"}[schema.kind], (name, kind)
            if kind == "Real":
                assert typed.get("unit") == schema.unit and math.isfinite(float(typed.get("value"))), name
            seen.add(name)
    assert seen == set(expected)
