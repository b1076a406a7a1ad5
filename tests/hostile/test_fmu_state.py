"""Hostile FMU states through the FMI interface, in child processes: pickle payloads, garbage, truncated and
corrupted blobs, other models' and other builds' states, wrong versions, shapes and types. Each is refused
with fmi2Error and its reason, runs no code, writes nothing and leaves the instance as it was; a valid
state still restores exactly, also into a fresh instance."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
from fmpy import extract

pytestmark = pytest.mark.slow       # each case drives an FMU in a child process

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu"))
from fmu_helpers import ERROR, OK, run_child  # noqa: E402

MODELS = ("Disc", "Controller", "SoftLayer")
STEP = {"Disc": 0.01, "Controller": 0.01, "SoftLayer": 1e-4}        # [s]
OTHER = {"Disc": "Controller", "Controller": "Disc", "SoftLayer": "Disc"}

# The child re-implements the documented format (fmu_src/state_format.py's docstring) to craft states.
CHILD = r"""
import builtins, os, pickle, random, struct, zlib
folder, other_folder, marker, dt = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
FIXED = struct.Struct("<8sHHIQ")

def parse(blob):
    magic, version, reserved, crc, n = FIXED.unpack_from(blob)
    header = json.loads(blob[FIXED.size:FIXED.size + n])
    offset, arrays = FIXED.size + n, {}
    for name, dtype, shape in header.pop("arrays"):
        size = math.prod(shape) * 8 if dtype != "|b1" else math.prod(shape)
        arrays[name] = [dtype, shape, blob[offset:offset + size]]
        offset += size
    return header, arrays

def pack(header, arrays, version=1):
    specs = [[name, dtype, shape] for name, (dtype, shape, _) in arrays.items()]
    head = json.dumps({**header, "arrays": specs}).encode()
    body = head + b"".join(data for _, _, data in arrays.values())
    return FIXED.pack(b"\x89SRSTATE", version, 0, zlib.crc32(body), len(head)) + body

def changed(blob, edit):
    header, arrays = parse(blob)
    edit(header, arrays)
    return pack(header, arrays)

def longer(arrays, name):
    dtype, shape, data = arrays[name]
    arrays[name] = [dtype, [shape[0] + 1], data + struct.pack("<d", 0.0)]

def first_model_field(header, arrays):
    fields = [k for k in arrays if k.startswith("model.") and arrays[k][0] == "<f8" and arrays[k][1]]
    if fields:
        longer(arrays, fields[0])
    else:
        arrays["model.extra"] = ["<f8", [1], struct.pack("<d", 0.0)]

def nan_output(header, arrays):
    dtype, shape, data = arrays["outputs.0"]
    arrays["outputs.0"] = [dtype, shape, struct.pack("<d", math.nan) + data[8:]]

def float_parameter(header):
    return next(k for k, v in header["parameters"].items() if type(v) is float)

class Payload:                      # unpickling it would create the marker file
    def __reduce__(self):
        return (builtins.open, (marker, "x"))

s = Slave(Path(folder), "victim")
s.initialize()
for _ in range(2):
    assert s.step(dt) == OK
saved_time, before = s.time, s.outputs()
blob = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
assert s.step(dt) == OK
after = s.outputs()
other = Slave(Path(other_folder), "other")
other.initialize()
other_state = other.fmu.getFMUstate()
other_blob = other.fmu.serializeFMUstate(other_state)
header, _ = parse(blob)

blobs = {                           # refused by fmi2DeSerializeFMUstate
    "pickle": pickle.dumps(Payload()),
    "pickle_protocol_0": pickle.dumps(Payload(), protocol=0),
    "garbage": bytes(random.Random(1).randrange(256) for _ in range(4096)),
    "empty": b"",
    "fixed_header_only": blob[:FIXED.size],
    "truncated": blob[:len(blob) // 2],
    "trailing_bytes": blob + b"\0",
    "corrupted": blob[:-1] + bytes([blob[-1] ^ 0xFF]),
    "version_2": pack(*parse(blob), version=2),
    "json_not_an_object": FIXED.pack(b"\x89SRSTATE", 1, 0, zlib.crc32(b"[]"), 2) + b"[]",
    "missing_fields": changed(blob, lambda h, a: h.pop("phase")),
    "unknown_dtype": changed(blob, lambda h, a: a.__setitem__("inputs.0", ["|O", a["inputs.0"][1], a["inputs.0"][2]])),
    "other_model": other_blob,
}
states = {                          # parsed, then refused by fmi2SetFMUstate
    "other_build": changed(blob, lambda h, a: h.__setitem__("guid", "{00000000-0000-0000-0000-000000000000}")),
    "other_interface": changed(blob, lambda h, a: h.__setitem__("interface", "0" * 32)),
    "input_shape": changed(blob, lambda h, a: longer(a, "inputs.0")),
    "model_shape": changed(blob, first_model_field),
    "parameter_type": changed(blob, lambda h, a: h["parameters"].__setitem__(float_parameter(h), "5")),
    "missing_parameter": changed(blob, lambda h, a: h["parameters"].pop(float_parameter(h))),
    "nan_output": changed(blob, nan_output),
    "unknown_phase": changed(blob, lambda h, a: h.__setitem__("phase", "running")),
    "infinite_time": changed(blob, lambda h, a: h.__setitem__("time", 1e999)),
}
out = {"deserialize": {}, "set": {}}
for name, data in blobs.items():
    out["deserialize"][name] = s.record(s.fmu.deSerializeFMUstate, data)
for name, data in states.items():
    state = s.fmu.deSerializeFMUstate(data)
    out["set"][name] = s.record(s.fmu.setFMUstate, state)
    s.fmu.freeFMUstate(state)
out["set"]["other_model_in_memory"] = s.record(s.fmu.setFMUstate, other_state)
out["unchanged"] = s.outputs() == after
out["steps_on"] = s.step(dt)
restored = s.fmu.deSerializeFMUstate(blob)
out["restore"] = s.record(s.fmu.setFMUstate, restored)
out["restored_exactly"] = s.outputs() == before
s.time = saved_time
out["steps_after_restore"] = s.step(dt)
out["same_step"] = s.outputs() == after
twin = Slave(Path(folder), "twin")          # a fresh, uninitialised instance of the same FMU
out["restore_into_fresh"] = twin.record(twin.fmu.setFMUstate, twin.fmu.deSerializeFMUstate(blob))
twin.time = saved_time
out["fresh_step"] = twin.step(dt)
out["fresh_same_step"] = twin.outputs() == after
out["marker_exists"] = os.path.exists(marker)
out["cwd"] = os.listdir(".")
emit(out)
"""

DESERIALIZE_REFUSALS = {
    "pickle": "not a softroll FMU state (wrong magic bytes)",
    "pickle_protocol_0": "not a softroll FMU state (wrong magic bytes)",
    "garbage": "not a softroll FMU state (wrong magic bytes)",
    "empty": "truncated: 0 bytes",
    "fixed_header_only": "truncated: 24 bytes, the header alone needs",
    "truncated": "truncated",
    "trailing_bytes": "trailing bytes",
    "corrupted": "checksum mismatch",
    "version_2": "state format version 2, this FMU reads version 1",
    "json_not_an_object": "not the fields of a softroll FMU state",
    "missing_fields": "not the fields of a softroll FMU state",
    "unknown_dtype": "corrupt array description",
    "other_model": "a state of model '{other}', this FMU is '{model}'",
}
SET_REFUSALS = {
    "other_build": "a state of another build of {model} (GUID {{00000000-0000-0000-0000-000000000000}})",
    "other_interface": "other variables",
    "input_shape": "array inputs.0 is <f8[",
    "model_shape": "model field",
    "parameter_type": "must be float, got str",
    "missing_parameter": "the parameters differ",
    "nan_output": "array outputs.0 holds non-finite values",
    "unknown_phase": "unknown state 'running'",
    "infinite_time": "time must be a finite number",
    "other_model_in_memory": "not a state of a {model} FMU",
}


@pytest.fixture(scope="module")
def results(fmu_dir, tmp_path_factory) -> dict[str, dict]:
    """The child's findings per model (one child process each)."""
    root = tmp_path_factory.mktemp("hostile_state")
    folders = {m: extract(str(fmu_dir / f"{m}.fmu"), str(root / m)) for m in MODELS}
    found = {}
    for model in MODELS:
        cwd = root / f"cwd_{model}"
        cwd.mkdir()
        found[model] = run_child(CHILD, folders[model], folders[OTHER[model]], root / f"marker_{model}",
                                 STEP[model], cwd=cwd)
        found[model]["marker_path"] = str(root / f"marker_{model}")
    return found


@pytest.mark.parametrize("model", MODELS)
def test_malformed_or_foreign_blobs_are_refused_at_deserialization(results, model):
    got = results[model]["deserialize"]
    for case, message in DESERIALIZE_REFUSALS.items():
        status, log = got[case]
        assert status == ERROR and "fmi2DeSerializeFMUstate refused" in log, (case, got[case])
        assert message.format(model=model, other=OTHER[model]) in log, (case, log)


@pytest.mark.parametrize("model", MODELS)
def test_states_that_do_not_fit_the_instance_are_refused_when_set(results, model):
    got = results[model]["set"]
    for case, message in SET_REFUSALS.items():
        status, log = got[case]
        assert status == ERROR and "fmi2SetFMUstate refused" in log, (case, got[case])
        assert message.format(model=model) in log, (case, log)


@pytest.mark.parametrize("model", MODELS)
def test_no_blob_runs_code_writes_files_or_changes_the_instance(results, model):
    r = results[model]
    assert not r["marker_exists"] and not Path(r["marker_path"]).exists()
    assert r["cwd"] == []                                   # nothing written in the child's folder either
    assert r["unchanged"] and r["steps_on"] == OK


@pytest.mark.parametrize("model", MODELS)
def test_a_valid_state_still_restores_exactly_also_into_a_fresh_instance(results, model):
    r = results[model]
    assert r["restore"] == [OK, ""] and r["restored_exactly"]
    assert r["steps_after_restore"] == OK and r["same_step"]
    assert r["restore_into_fresh"][0] == OK and r["fresh_step"] == OK and r["fresh_same_step"]
