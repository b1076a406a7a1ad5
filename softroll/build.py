"""Build the softroll FMUs and system files; ``build_fmu.py`` and ``softroll build`` call :func:`build_all`.

Writes into a folder (default :func:`default_fmu_dir`):

* ``SoftLayer.fmu``, ``Disc.fmu``, ``Controller.fmu``: pythonfmu 0.7.0 co-simulation FMUs with
  canGetAndSetFMUstate and canSerializeFMUstate, whose linux64 binary is softroll's native loader
  (``fmu_src/native``: no LD_PRELOAD, PYTHONHOME or PYTHONPATH needed, clean exit in C hosts; pythonfmu's
  own binary where no C compiler is found), each with ``resources/OspModelDescription.xml`` and a
  copy ``<Model>_OspModelDescription.xml`` beside it (where libcosim looks for it), and
  ``resources/start_values.json``: the start value of every parameter and input in Case 2, or in the case
  :func:`build_all` is given (:func:`softroll.fmus.start_values`), which the slave declares, and the
  hash-checked bytecode of each of its Python modules for the building interpreter (a host need not compile them
  each time it extracts the FMU);
* ``SoftContactRolling.ssp`` and ``OspSystemStructure.xml`` of that case (:func:`softroll.fmus.write_system_files`);
* ``build_manifest.json``: content hashes; only what changed is rebuilt.

Unique-name scheme: the FMUs share one interpreter in a host, so each FMU bundles softroll's code under a
package name of its own, ``softroll_fmu_<instance>`` (:attr:`FmuSpec.bundle`), laid out as softroll is: its one
component package (``softlayer``, ``disc`` or ``controller``), the FMI support (the fmu_src modules of
:data:`SUPPORT_MODULES`) as ``fmu_src`` and the parameter schema as ``schema.py``; the slave script's
``from softroll...`` and ``import softroll...`` lines are rewritten to it. pythonfmu itself is bundled
identically in all three. Each FMU is built in a fresh interpreter (``python -m pythonfmu build``) so that
building leaves no slave module cached in the caller's ``sys.modules``.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import py_compile
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Callable, Iterable, Optional, Sequence

import platformdirs
from fmpy import read_model_description

from softroll.cosim import write_osp_model_description
from softroll.fmu_src import native

from .fmu_docs import documentation_html
from .fmus import FMUS, OSP_FILE, SSP_FILE, FmuSpec, fmu_by_model, start_values, write_system_files
from .scenarios import FMU_STEP, RollConfig

__all__ = ["BuildError", "MANIFEST", "START_VALUES", "SUPPORT_MODULES", "build_all", "build_standalone_all",
           "built_hashes", "default_fmu_dir", "default_standalone_dir",
           "ensure_fmus", "is_stale", "main", "source_hashes"]

MANIFEST = "build_manifest.json"
START_VALUES = "start_values.json"
PYTHONFMU_FLAGS = ("--handle-state", "--serialize-state")   # canGetAndSetFMUstate, canSerializeFMUstate
#: The FMI support every FMU bundles as a package of its own name: fmu_src's package module and the modules it imports
SUPPORT_MODULES = ("__init__.py", "variables.py", "state_format.py", "state_machine.py")
Log = Optional[Callable[[str], None]]


class BuildError(RuntimeError):
    """An FMU or system file could not be built; the message says which and why."""


def default_fmu_dir() -> Path:
    """Where the FMUs are built and looked for when no ``--out`` is given: $SOFTROLL_FMU_DIR, else ``fmu`` in
    softroll's user cache folder (platformdirs: ``$XDG_CACHE_HOME/softroll/fmu``, by default
    ``~/.cache/softroll/fmu``, on Linux); never a folder of the installed package."""
    folder = os.environ.get("SOFTROLL_FMU_DIR")
    return Path(folder) if folder else platformdirs.user_cache_path("softroll") / "fmu"


# ---------------------------------------------------------------------------- staging and hashing
def _package_dir(name: str) -> Path:
    """The folder of the package ``softroll.<name>`` (``name`` a component, or "" for softroll itself)."""
    import softroll

    folder = Path(softroll.__file__).parent if not name else Path(softroll.__file__).parent / name
    if name and not folder.is_dir():                    # a source checkout: the components sit beside softroll/
        folder = Path(softroll.__file__).parent.parent / name
    if not (folder / "__init__.py").is_file():
        raise BuildError(f"package softroll.{name} not found at {folder} (reinstall softroll)")
    return folder


_IMPORT = re.compile(r"^(\s*)(from|import) softroll\b", re.M)


def _bundle_init(spec: FmuSpec) -> bytes:
    """The ``__init__.py`` of an FMU's bundle: a docstring saying what it holds."""
    return (f'"""softroll\'s code bundled in {spec.model}.fmu under a name of its own ({spec.bundle}): the FMUs '
            f'of a host share one interpreter.\n\nIts {spec.package}/ is softroll.{spec.package}, its fmu_src/ the '
            f'FMI support of softroll.fmu_src, its schema.py softroll.schema.\n"""\n').encode()


#: a reference to one of softroll's packages left in a slave script after its imports were rewritten
_LEFT = re.compile(r"\bsoftroll\.(fmu_src|softlayer|disc|controller|cosim)\b")


def _staged_files(spec: FmuSpec, config: RollConfig) -> dict[str, bytes]:
    """Every file the FMU bundles besides pythonfmu, by path relative to the FMU's resources/; its start values
    are those of ``config``. The slave script's imports of softroll are rewritten to the FMU's bundle."""
    src = _package_dir("fmu_src")
    script = _IMPORT.sub(rf"\1\2 {spec.bundle}", (src / spec.script).read_text(encoding="utf-8"))
    left = [line for line in script.splitlines() if _LEFT.search(line)]
    if left:
        raise BuildError(f"{spec.script} still refers to softroll's packages after staging: {left[0].strip()!r}; "
                         "only import lines starting 'from softroll' or 'import softroll' are rewritten")
    starts = json.dumps({"experiment": {"start_time": 0.0, "stop_time": config.stop_time, "step_size": FMU_STEP},
                         "values": start_values(config, spec.instance)}, indent=1, sort_keys=True)
    bundle = spec.bundle
    files = {spec.script: script.encode(), START_VALUES: starts.encode(), f"{bundle}/__init__.py": _bundle_init(spec),
             f"{bundle}/schema.py": (_package_dir("") / "schema.py").read_bytes(),
             **{f"{bundle}/fmu_src/{name}": (src / name).read_bytes() for name in SUPPORT_MODULES}}
    package = _package_dir(spec.package)
    for path in sorted(package.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            files[f"{bundle}/{spec.package}/{path.relative_to(package).as_posix()}"] = path.read_bytes()
    return files


def _digest(parts: Iterable[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    for name, data in parts:
        h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def _fmu_hash(spec: FmuSpec, files: dict[str, bytes]) -> str:
    import pythonfmu
    extra = {"pythonfmu": pythonfmu.__version__.encode(), "flags": " ".join(PYTHONFMU_FLAGS).encode(),
             "osp": write_osp_model_description(spec.ports),
             "loader": native.SOURCE.read_bytes() + native.HEADER.read_bytes(),
             "runtime": native.runtime_text().encode(), "bytecode": sys.implementation.cache_tag.encode()}
    return _digest(sorted({**files, **{f"<{k}>": v for k, v in extra.items()}}.items()))


_RANGES_PROBE = """
import importlib, json, sys
sys.path.insert(0, sys.argv[1])
slave = getattr(importlib.import_module(sys.argv[2]), sys.argv[3])(instance_name="probe", resources=sys.argv[1])
print(json.dumps(slave.parameter_ranges()))
"""


def _parameter_ranges(spec: FmuSpec, stage: Path) -> dict[str, str]:
    """The allowed values of each parameter, from the staged slave itself (in a fresh interpreter)."""
    run = subprocess.run([sys.executable, "-c", _RANGES_PROBE, str(stage), Path(spec.script).stem, spec.model],
                         cwd=stage, capture_output=True, text=True)
    if run.returncode != 0:
        raise BuildError(f"reading the parameter ranges of {spec.model} failed:\n{run.stderr[-3000:]}")
    return json.loads(run.stdout)


def _build_one(spec: FmuSpec, files: dict[str, bytes], out_dir: Path) -> Path:
    """Stage ``files``, run ``python -m pythonfmu build`` in a fresh interpreter, add the OSP description."""
    osp = write_osp_model_description(spec.ports)
    with tempfile.TemporaryDirectory(prefix=f"softroll_{spec.instance}_") as tmp:
        stage, dest = Path(tmp) / "stage", Path(tmp) / "out"
        for name, data in files.items():
            (stage / name).parent.mkdir(parents=True, exist_ok=True)
            (stage / name).write_bytes(data)
        project = [str(stage / spec.bundle), str(stage / START_VALUES)]
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(stage / spec.script), "-d", str(dest),
               *PYTHONFMU_FLAGS, *project]
        run = subprocess.run(cmd, cwd=stage, capture_output=True, text=True)
        built = dest / f"{spec.model}.fmu"
        if run.returncode != 0 or not built.is_file():
            raise BuildError(f"building {spec.model}.fmu failed (exit {run.returncode}):\n{run.stderr[-3000:]}")
        with zipfile.ZipFile(built, "a", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("resources/OspModelDescription.xml", osp)
            fmu.writestr("documentation/index.html", documentation_html(spec, read_model_description(str(built)),
                                                                       _parameter_ranges(spec, stage)))
            _add_bytecode(fmu, Path(tmp) / "bytecode")
        native.install(built)       # our native binary (pythonfmu's stays, with a warning, without a compiler)
        target = out_dir / f"{spec.model}.fmu"
        shutil.move(str(built), str(target))
    (out_dir / f"{spec.model}_OspModelDescription.xml").write_bytes(osp)
    return target


def _add_bytecode(fmu: zipfile.ZipFile, work: Path) -> None:
    """Add the bytecode of every Python source under resources/, for this interpreter (``__pycache__``), so
    that a host does not compile the FMU's modules each time it extracts it: hash-checked (PEP 552), as an
    extracted file's modification time is the extraction's. An interpreter of another version ignores them."""
    sources = [name for name in fmu.namelist() if name.startswith("resources/") and name.endswith(".py")]
    for name in sources:
        source = work / name
        source.parent.mkdir(parents=True, exist_ok=True)
        source.write_bytes(fmu.read(name))
        cached = Path(importlib.util.cache_from_source(str(source)))
        py_compile.compile(str(source), cfile=str(cached), dfile=name, doraise=True,
                           invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
        fmu.write(cached, cached.relative_to(work).as_posix())


# ---------------------------------------------------------------------------- library API
def _select(models: Optional[Sequence[str]]) -> list[FmuSpec]:
    return [fmu_by_model(m) for m in models] if models else list(FMUS)


def _system_hash(fmu_hashes: dict[str, str]) -> str:
    parts = [(f"<fmu {k}>", v.encode()) for k, v in sorted(fmu_hashes.items())]
    for package in ("", "cosim", "softlayer", "disc"):   # the system files and the Case 2 equilibrium
        root = _package_dir(package)
        parts += [(f"softroll/{package}/{p.relative_to(root)}", p.read_bytes()) for p in sorted(root.rglob("*.py"))
                  if "__pycache__" not in p.parts]
    return _digest(parts)


def _load_manifest(out_dir: Path) -> dict:
    try:
        manifest = json.loads((out_dir / MANIFEST).read_text())
        return manifest if isinstance(manifest, dict) else {}
    except (OSError, ValueError):
        return {}


def _current(specs: list[FmuSpec], config: RollConfig | None = None) -> tuple[dict[str, dict[str, bytes]],
                                                                            dict[str, str]]:
    config = config or RollConfig()
    files = {s.model: _staged_files(s, config) for s in specs}
    return files, {s.model: _fmu_hash(s, files[s.model]) for s in specs}


def _case_for(nx: Optional[int]) -> RollConfig:
    """Case 2, with ``nx`` elements along the layer where given (what :func:`ensure_fmus` builds for it)."""
    case = RollConfig()
    return case if nx is None or nx == case.layer.nx else replace(case, layer=replace(case.layer, nx=nx))


def source_hashes(nx: Optional[int] = None) -> dict[str, str]:
    """Model -> the hash of what this code would build into that FMU (its sources, pythonfmu, the loader), for
    Case 2 with ``nx`` elements along the layer where given (:func:`ensure_fmus`)."""
    return _current(list(FMUS), _case_for(nx))[1]


def built_hashes(out_dir: Path) -> dict[str, str]:
    """Model -> the hash of the FMU built in ``out_dir`` (its manifest; empty where none was built)."""
    return dict(_load_manifest(Path(out_dir)).get("fmus", {}))


def is_stale(out_dir: Optional[Path] = None, config: Optional[RollConfig] = None) -> bool:
    """True if any FMU or system file in ``out_dir`` (default :func:`default_fmu_dir`) is missing or out of date
    for ``config`` (default Case 2, as :func:`build_all`)."""
    out_dir = Path(out_dir) if out_dir else default_fmu_dir()
    manifest = _load_manifest(out_dir)
    _, hashes = _current(list(FMUS), config)
    if any(manifest.get("fmus", {}).get(m) != h or not (out_dir / f"{m}.fmu").is_file() for m, h in hashes.items()):
        return True
    return manifest.get("system") != _system_hash(hashes) or not all(
        (out_dir / f).is_file() for f in (SSP_FILE, OSP_FILE))


def build_all(out_dir: Optional[Path] = None, force: bool = False, *,
              models: Optional[Sequence[str]] = None, log: Log = print,
              config: Optional[RollConfig] = None) -> list[Path]:
    """Build what changed; return the FMU paths, then the SSP and OspSystemStructure.xml paths.

    Parameters
    ----------
    out_dir : Path | None — output folder (default :func:`default_fmu_dir`)
    force : bool — rebuild everything
    models : sequence of str | None — only these FMUs (e.g. ``("Disc", "Controller")``); the system files
        need all three and are written only when ``models`` is None
    log : callable — receives one line per rebuilt artefact (``None`` for silence)
    config : RollConfig | None — the case whose start values the FMUs declare and the system files set up (default
        Case 2, ``RollConfig()``); its ``layer.nx`` fixes the length of SoftLayer's surface arrays
        (:func:`ensure_fmus` builds Case 2 on another mesh this way)
    """
    config = config or RollConfig()
    out_dir = Path(out_dir) if out_dir else default_fmu_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    specs = _select(models)
    manifest = _load_manifest(out_dir)
    if manifest.pop("standalone", False):                 # standalone FMUs there: replaced by ordinary ones
        manifest = {}
    known = manifest.setdefault("fmus", {})
    files, hashes = _current(specs, config)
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
        outputs = [out_dir / SSP_FILE, out_dir / OSP_FILE]
        if rebuilt or manifest.get("system") != system or not all(p.is_file() for p in outputs):
            manifest.pop("system", None)
            write_system_files(out_dir, config)
            manifest["system"] = system
            if log:
                log(f"wrote {outputs[0]}, {outputs[1]}")
        written += outputs
    (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2))
    return written


def default_standalone_dir() -> Path:
    """Where ``build --standalone`` writes when no ``--out`` is given: beside :func:`default_fmu_dir`."""
    folder = default_fmu_dir()
    return folder.with_name(folder.name + "-standalone")


def build_standalone_all(out_dir: Optional[Path] = None, *, log: Log = print,
                         config: Optional[RollConfig] = None) -> list[Path]:
    """Build the standalone FMUs (:mod:`softroll.standalone`) of ``config`` (default Case 2) into ``out_dir``
    (default :func:`default_standalone_dir`), from ordinary ones built for it, and the system files that bind
    them; returns the FMU paths, then the SSP and OspSystemStructure.xml paths. Always builds."""
    from .standalone import build_standalone, check_can_build

    check_can_build()
    config = config or RollConfig()
    out_dir = Path(out_dir) if out_dir else default_standalone_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MANIFEST).unlink(missing_ok=True)          # half-built: neither ordinary nor standalone
    with tempfile.TemporaryDirectory(prefix="softroll_ordinary_") as tmp:
        ordinary = build_all(Path(tmp), log=None, config=config)
        fmus = [build_standalone(path, out_dir / path.name, log) for path in ordinary[:len(FMUS)]]
        manifest = {**_load_manifest(Path(tmp)), "standalone": True}    # the sources' hashes: stale as they are
    for spec in FMUS:
        (out_dir / f"{spec.model}_OspModelDescription.xml").write_bytes(write_osp_model_description(spec.ports))
    outputs = write_system_files(out_dir, config)
    (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2))
    if log:
        log(f"wrote {outputs[0]}, {outputs[1]}")
    return fmus + outputs


@contextmanager
def _build_lock(folder: Path):
    """An exclusive lock on ``folder`` while it is checked and built, so that processes sharing it (Dask
    workers on one machine) never build into it at the same time."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".build.lock", "w") as lock:
        try:
            import fcntl
        except ImportError:             # not POSIX: no lock
            yield
            return
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def ensure_fmus(fmu_dir: Optional[Path] = None, log: Log = None, *, nx: Optional[int] = None) -> Path:
    """The FMU folder, rebuilt first where :func:`is_stale` says so: Case 2's FMUs, with a SoftLayer of ``nx``
    elements along the layer where given (``layer.nx`` is structural: it fixes the surface arrays). The default
    folder is :func:`default_fmu_dir`, and for another nx than Case 2's the folder beside it with ``-nx<nx>``
    appended (``fmu-nx400``), so that Case 2's FMUs stay as they are."""
    case = _case_for(nx)                                             # LayerParameters checks nx
    if fmu_dir is None:
        fmu_dir = default_fmu_dir()
        if case.layer.nx != RollConfig().layer.nx:
            fmu_dir = fmu_dir.with_name(f"{fmu_dir.name}-nx{case.layer.nx}")
    fmu_dir = Path(fmu_dir)
    with _build_lock(fmu_dir):
        if is_stale(fmu_dir, case):
            if _load_manifest(fmu_dir).get("standalone"):     # never replaced by ordinary ones behind one's back
                raise BuildError(f"the standalone FMUs in {fmu_dir} were built from other sources or for another "
                                 f"case: rebuild them with softroll build --standalone --out {fmu_dir}")
            if log:
                log(f"building the FMUs into {fmu_dir} ...")
            build_all(fmu_dir, log=log, config=case)
    return fmu_dir


def main(argv: Optional[Sequence[str]] = None) -> int:
    """CLI: build into ``--out`` (default :func:`default_fmu_dir`) and print the paths; exit 1 on a build error."""
    parser = argparse.ArgumentParser(description="Build the softroll FMUs, SSP and OspSystemStructure.xml.")
    parser.add_argument("--out", type=Path, default=None, help=f"output folder (default {default_fmu_dir()})")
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
