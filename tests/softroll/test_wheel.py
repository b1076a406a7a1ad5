"""softroll as it leaves the repository: ``python -m build`` makes an sdist and an abi3 wheel that claims one
name, ``softroll``, in site-packages; the wheel, installed (not editable) into a fresh venv, runs
``softroll demo`` from an empty folder and writes its FMUs into the user cache folder, not into site-packages.

Slow (a build, a venv with softroll's dependencies, the demo); it needs the package index that CI has."""
from __future__ import annotations

import os
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _run(cmd: list[str], **kwargs) -> subprocess.CompletedProcess:
    run = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    assert run.returncode == 0, f"{' '.join(map(str, cmd))}: exit {run.returncode}\n{run.stdout[-3000:]}\n" \
                                f"{run.stderr[-3000:]}"
    return run


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """The sdist and the wheel, built by ``python -m build`` from a copy of the tracked files (so that the
    build leaves nothing in the repository); the wheel is built from the sdist, as ``build`` does."""
    pytest.importorskip("build", reason="python -m build needs the 'build' package (softroll[test])")
    work = tmp_path_factory.mktemp("wheel")
    source = work / "source"
    files = _run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO).stdout
    for name in filter(None, files.split("\0")):
        if (REPO / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            (source / name).write_bytes((REPO / name).read_bytes())
    _run([sys.executable, "-m", "build", "--outdir", str(work / "dist"), str(source)], timeout=600)
    return work / "dist"


def test_build_makes_an_sdist_and_an_abi3_wheel_that_claims_only_softroll(dist):
    (wheel,) = dist.glob("*.whl")
    (sdist,) = dist.glob("*.tar.gz")
    assert wheel.name.endswith("-cp311-abi3-linux_x86_64.whl"), wheel.name      # one build for 3.11 and later
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    tops = {name.split("/")[0] for name in names}
    assert tops == {"softroll", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"}, tops
    for part in ("softlayer", "disc", "controller", "cosim", "cosim/algorithms", "fmu_src", "fmu_src/native"):
        assert f"softroll/{part}/__init__.py" in names, part
    assert {"softroll/softlayer/_kernel.abi3.so", "softroll/softlayer/_kernel.c",
            "softroll/fmu_src/native/softroll_fmi2.c", "softroll/fmu_src/native/softroll_proxy.c",
            "softroll/fmu_src/native/softroll_native.h", "softroll/fmu_src/native/softroll_server.c",
            "softroll/fmu_src/native/softroll_channel.h", "softroll/schema.py"} <= set(names)
    with tarfile.open(sdist) as archive:
        members = {Path(m).relative_to(Path(m).parts[0]).as_posix() for m in archive.getnames() if "/" in m}
    assert {"setup.py", "pyproject.toml", "README.md", "softlayer/_kernel.c", "fmu_src/native/softroll_fmi2.c",
            "cosim/master.py", "softroll/cli.py"} <= members


def test_the_installed_wheel_runs_the_demo_from_an_empty_folder(dist, tmp_path):
    (wheel,) = dist.glob("*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    python = venv / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "--quiet", str(wheel)], timeout=900)
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    before = {p.name for p in site.iterdir()}
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SOFTROLL_", "PYTHON", "VIRTUAL_ENV"))}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    run = _run([str(venv / "bin" / "softroll"), "demo", "--quiet"], cwd=empty, env=env, timeout=900)
    assert (empty / "report" / "README.md").is_file(), run.stdout[-2000:]
    fmus = tmp_path / "cache" / "softroll" / "fmu"
    assert {p.name for p in fmus.glob("*.fmu")} == {"SoftLayer.fmu", "Disc.fmu", "Controller.fmu"}
    assert {p.name for p in site.iterdir()} == before              # nothing written into site-packages
    assert not (site / "dist").exists() and not (site / "softroll" / "dist").exists()
    kernel = _run([str(python), "-c", "from softroll.softlayer import kernel; print(kernel.NAME)"], cwd=empty, env=env)
    assert kernel.stdout.strip() == "compiled"
