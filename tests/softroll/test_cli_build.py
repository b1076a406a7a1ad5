"""`softroll build` and `python build_fmu.py`: where they build ($SOFTROLL_FMU_DIR, --out; never the repository's
dist/ in the tests), what they list, and that nothing imports the ``build_fmu.py`` script."""
from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from softroll import build
from softroll.cli import main
from softroll.fmus import FMUS, OSP_FILE, SSP_FILE

REPO = Path(__file__).resolve().parents[2]
EXPECTED = [f"{spec.model}.fmu" for spec in FMUS] + [SSP_FILE, OSP_FILE]

pytestmark = pytest.mark.usefixtures("softroll_env")


def test_build_defaults_to_softroll_fmu_dir_and_rebuilds_nothing_up_to_date(fmu_dir, tmp_path, capsys):
    assert build.default_fmu_dir() == fmu_dir                         # $SOFTROLL_FMU_DIR
    target = tmp_path / "files.json"
    assert main(["build", "--json", str(target)]) == 0
    assert capsys.readouterr().out == ""                               # up to date: nothing built, nothing said
    assert json.loads(target.read_text())["files"] == [str(fmu_dir / name) for name in EXPECTED]


def test_without_softroll_fmu_dir_the_fmus_go_to_the_user_cache_never_into_the_package(monkeypatch, tmp_path):
    import softroll

    monkeypatch.delenv("SOFTROLL_FMU_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert build.default_fmu_dir() == tmp_path / "cache" / "softroll" / "fmu"      # the XDG rule (platformdirs)
    monkeypatch.delenv("XDG_CACHE_HOME")
    folder = build.default_fmu_dir()
    assert folder == Path.home() / ".cache" / "softroll" / "fmu"
    assert Path(softroll.__file__).resolve().parent not in folder.resolve().parents
    assert REPO not in folder.resolve().parents


@pytest.mark.slow
def test_build_out_folder_and_force(fmu_dir, tmp_path, capsys):
    out = tmp_path / "fmu"
    shutil.copytree(fmu_dir, out)
    assert main(["build", "--out", str(out), "--force", "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["files"] == [str(out / name) for name in EXPECTED]
    assert not build.is_stale(out)
    for name in EXPECTED[:3]:                                          # rebuilt: newer than the copies
        assert (out / name).stat().st_mtime >= (fmu_dir / name).stat().st_mtime


def _surface_nodes(folder: Path) -> tuple[int, int]:
    """(surface nodes, the layer.nx start value) of the SoftLayer FMU in ``folder``."""
    from fmpy import read_model_description
    variables = read_model_description(str(folder / "SoftLayer.fmu")).modelVariables
    starts = {v.name: v.start for v in variables}
    return sum(name.startswith("surface.uy[") for name in starts), int(starts["layer.nx"])


@pytest.mark.slow
def test_build_set_builds_the_fmus_of_another_case(tmp_path, capsys):
    """``softroll build --set nx=60 --out DIR``: FMUs whose SoftLayer has 61 surface nodes and declares layer.nx =
    60 (stale for Case 2); a value out of range is refused with its parameter named, building nothing."""
    from dataclasses import replace
    from softroll.scenarios import RollConfig
    out = tmp_path / "fmu60"
    assert main(["build", "--set", "nx=60", "--set", "mu_static=0.6", "--out", str(out), "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["files"] == [str(out / name) for name in EXPECTED]
    assert _surface_nodes(out) == (61, 60)
    case = RollConfig()
    case = replace(case, layer=replace(case.layer, nx=60), contact=replace(case.contact, mu_static=0.6))
    assert build.is_stale(out) and not build.is_stale(out, case)
    bad = tmp_path / "bad"
    assert main(["build", "--set", "nx=0", "--out", str(bad)]) != 0
    assert "nx" in capsys.readouterr().err and not (bad / "SoftLayer.fmu").exists()


@pytest.mark.slow
def test_a_cosimulation_on_another_mesh_builds_its_fmus_beside_case_2s(fmu_dir):
    """run_cosim with layer.nx = 60 and no fmu_dir builds (once) and runs FMUs for it in the folder beside the
    default one (``-nx60``); Case 2's FMUs are left as they are."""
    from dataclasses import replace
    from softroll.run_cosim import run_cosim
    from softroll.scenarios import RollConfig
    before = build.built_hashes(fmu_dir)
    config = RollConfig(stop_time=0.02)
    result = run_cosim(replace(config, layer=replace(config.layer, nx=60)))
    assert result.steps >= 16 and result.series["contact_nodes"][-1] > 0
    beside = fmu_dir.with_name(f"{fmu_dir.name}-nx60")
    assert _surface_nodes(beside) == (61, 60) and build.built_hashes(fmu_dir) == before
    assert build.ensure_fmus(nx=60) == beside


def test_build_fmu_script_builds_into_out(fmu_dir, tmp_path):
    out = tmp_path / "script"
    shutil.copytree(fmu_dir, out)
    run = subprocess.run([sys.executable, str(REPO / "build_fmu.py"), "--out", str(out)], capture_output=True,
                         text=True, timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == [str(out / name) for name in EXPECTED]


def _python_files() -> list[Path]:
    roots = ["softroll", "cosim", "fmu_src", "softlayer", "disc", "controller", "benchmarks", "examples", "tests"]
    return sorted(p for root in roots if (REPO / root).is_dir() for p in (REPO / root).rglob("*.py")
                  if "__pycache__" not in p.parts)


def test_no_module_imports_the_build_fmu_script():
    offenders = []
    for path in _python_files():
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        except SyntaxError:             # a file being edited elsewhere: it imports nothing as it stands
            continue
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            offenders += [f"{path.relative_to(REPO)}:{node.lineno}" for n in names if n.split(".")[0] == "build_fmu"]
    assert offenders == [], offenders


def test_build_standalone_without_a_compiler_is_refused_before_any_work(monkeypatch, tmp_path, capsys):
    from softroll.fmu_src import native

    monkeypatch.setattr(native, "find_compiler", lambda: None)
    assert main(["build", "--standalone", "--out", str(tmp_path / "sa")]) == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line == ("softroll build: failed: StandaloneError: no C compiler ($CC, cc, gcc, clang): a standalone "
                    "FMU's binaries are compiled"), line
    assert not (tmp_path / "sa").exists() or not any((tmp_path / "sa").iterdir())
