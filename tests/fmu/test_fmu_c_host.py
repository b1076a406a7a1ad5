"""The FMUs in a minimal FMI 2.0 C host (tests/fmu/c_host/host.c): they run outside Python tools, given the
environment a pythonfmu FMU needs in a C process (docs/using-fmus.md, "C host").

pythonfmu 0.7.0's binary is not linked against libpython: the host preloads it (LD_PRELOAD, found through
sysconfig LIBDIR/INSTSONAME). PYTHONHOME pins the embedded interpreter to this Python's standard library
(without it, the prefix is guessed from the first ``python3`` on PATH), PYTHONPATH adds the site-packages
holding numpy and scipy. Where a C compiler is found, the build swaps in softroll's native loader
(``fmu_src.native``, tested in tests/fmu/native_host/), which needs none of these; they do it no harm.
"""
from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from fmpy import read_model_description

HOST_SOURCE = Path(__file__).with_name("c_host") / "host.c"
G = 9.81            # default gravity of Disc.fmu [m/s2]


def libpython() -> Path | None:
    """This interpreter's shared libpython (``LIBDIR/INSTSONAME``), None for a static build."""
    name = sysconfig.get_config_var("INSTSONAME")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not name:
        return None
    for folder in (sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")):
        if folder and os.path.isfile(os.path.join(folder, name)):
            return Path(folder, name)
    return None


def site_packages() -> list[str]:
    """sysconfig's site-packages and the folders numpy and scipy are imported from here."""
    import numpy
    import scipy
    paths = [sysconfig.get_paths()[key] for key in ("purelib", "platlib")]
    paths += [str(Path(module.__file__).resolve().parents[1]) for module in (numpy, scipy)]
    return list(dict.fromkeys(paths))


def host_environment(preload: bool = True) -> dict[str, str]:
    """The environment of the C host: no inherited PYTHON* variables, then PYTHONHOME, PYTHONPATH, LD_PRELOAD."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON") and k != "LD_PRELOAD"}
    home = sys.base_prefix if sys.base_prefix == sys.base_exec_prefix else f"{sys.base_prefix}:{sys.base_exec_prefix}"
    env.update(PYTHONHOME=home, PYTHONPATH=os.pathsep.join(site_packages()), PYTHONNOUSERSITE="1")
    if preload:
        env["LD_PRELOAD"] = " ".join(filter(None, (str(libpython()), os.environ.get("LD_PRELOAD"))))
    return env


@pytest.fixture(scope="session")
def host(tmp_path_factory) -> Path:
    """host.c compiled with gcc; skips where gcc, a shared libpython or a linux64 platform is missing."""
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        pytest.skip(f"the FMUs carry binaries/linux64 only, this is {sys.platform} {platform.machine()}")
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not found on PATH: cannot compile the C host")
    if libpython() is None:
        pytest.skip(f"no shared libpython for this interpreter (Py_ENABLE_SHARED = "
                    f"{sysconfig.get_config_var('Py_ENABLE_SHARED')}, INSTSONAME = "
                    f"{sysconfig.get_config_var('INSTSONAME')}, LIBDIR = {sysconfig.get_config_var('LIBDIR')})")
    binary = tmp_path_factory.mktemp("c_host") / "host"
    build = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-o", str(binary),
                            str(HOST_SOURCE), "-ldl"], capture_output=True, text=True, timeout=60)
    assert build.returncode == 0, build.stderr
    return binary


def run_host(host: Path, folder: Path, dt: float, steps: int, get: tuple[str, ...] = (),
             reals: dict[str, float] | None = None, booleans: dict[str, bool] | None = None,
             preload: bool = True) -> tuple[subprocess.CompletedProcess, list[list[float]]]:
    """Run the host on an extracted FMU, variables by name; returns the process and its "time value..." rows."""
    md = read_model_description(str(folder))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(host), "-m", md.coSimulation.modelIdentifier, "-u", md.guid, "-d", repr(dt), "-n", str(steps)]
    args += [a for name, value in (reals or {}).items() for a in ("-s", f"{vr[name]}={value!r}")]
    args += [a for name, value in (booleans or {}).items() for a in ("-b", f"{vr[name]}={int(value)}")]
    args += [a for name in get for a in ("-g", str(vr[name]))]
    run = subprocess.run([*args, str(folder)], capture_output=True, text=True, timeout=60,
                         env=host_environment(preload))
    rows = [[float(x) for x in line.split()] for line in run.stdout.splitlines()]
    return run, rows


def test_disc_falls_freely_in_c_host(host, unzipped):
    x0, y0, v_x0, m, dt, steps = 0.1, 0.3, 0.4, 2.0, 0.01, 10      # 0.1 s of free fall
    zero_efforts = {"contact.F_x": 0.0, "contact.F_y": 0.0, "contact.tau": 0.0, "actuator.F": 0.0}
    run, rows = run_host(host, unzipped["Disc"], dt, steps, ("contact.x", "contact.y", "contact.v_y",
                                                             "kinetic_energy"),
                         reals={"mass": m, "x0": x0, "y0": y0, "v_x0": v_x0, **zero_efforts})
    assert run.returncode == 0, run.stderr
    assert len(rows) == steps + 1
    for k, (t, x, y, v_y, energy) in enumerate(rows):
        assert t == pytest.approx(k * dt, abs=1e-15)
        assert x == pytest.approx(x0 + v_x0 * t, rel=1e-13)
        assert y == pytest.approx(y0 - 0.5 * G * t**2, rel=1e-13)
        assert v_y == pytest.approx(-G * t, rel=1e-13, abs=1e-15)
        assert energy == pytest.approx(0.5 * m * (v_x0**2 + (G * t)**2), rel=1e-12)


def rest_to_rest(t: float, start: float, travel: float, duration: float, t_start: float) -> tuple[float, float]:
    """Closed-form 7th-order rest-to-rest move s = 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7: x_d [m], v_d [m/s]."""
    u = min(max((t - t_start) / duration, 0.0), 1.0)
    s = 35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7
    ds = 140 * u**3 - 420 * u**4 + 420 * u**5 - 140 * u**6
    return start + travel * s, travel * ds / duration


def test_controller_follows_pd_law_in_c_host(host, unzipped):
    move = {"trajectory.start": 0.1, "trajectory.travel": 0.05, "trajectory.duration": 0.06,
            "trajectory.t_start": 0.02}
    kp, kd, x, v = 1500.0, 40.0, 0.105, 0.3                        # inputs held: before, during, after the move
    run, rows = run_host(host, unzipped["Controller"], 0.01, 10, ("actuator.F", "x_d", "v_d"),
                         reals={**move, "kp": kp, "kd": kd, "actuator.x": x, "actuator.v": v})
    assert run.returncode == 0, run.stderr
    assert len(rows) == 11
    for t, force, x_d, v_d in rows:
        x_ref, v_ref = rest_to_rest(t, *move.values())
        assert (x_d, v_d) == pytest.approx((x_ref, v_ref), rel=1e-10, abs=1e-12)
        assert force == pytest.approx(kp * (x_ref - x) + kd * (v_ref - v), rel=1e-10, abs=1e-9)


def test_layer_carries_disc_weight_in_c_host(host, unzipped):
    weight = 5.0 * G
    run, rows = run_host(host, unzipped["SoftLayer"], 1e-4, 0, ("contact.F_x", "contact.F_y", "contact.tau"),
                         reals={"initial.x": 0.075, "initial.weight": weight}, booleans={"initial.equilibrium": True})
    assert run.returncode == 0, run.stderr
    (t, f_x, f_y, tau), = rows
    assert t == 0.0 and f_y == pytest.approx(weight, rel=1e-6)     # static equilibrium: the layer carries m g
    assert abs(f_x) < 1e-6 * weight and abs(tau) < 1e-6 * weight * 0.05


def test_c_host_exits_nonzero_and_logs_the_cause(host, unzipped):
    run, rows = run_host(host, unzipped["Disc"], 0.01, 3, ("contact.y",), reals={"mass": -1.0})
    assert run.returncode == 1
    assert "[fmi2Error]" in run.stderr and "mass must be a finite number > 0 kg, got -1.0" in run.stderr, run.stderr
    assert "fmi2DoStep at t = 0 s returned fmi2Discard" in run.stderr, run.stderr
    assert len(rows) == 1                                          # the initial point only


def test_c_host_without_libpython_preloaded(host, unzipped):
    """pythonfmu 0.7.0's binary is not linked against libpython and cannot be loaded without the preload; the
    build replaces it with softroll's native loader where a C compiler is found (``fmu_src.native``, which
    records its interpreter in resources/softroll_python.txt), and that one loads libpython itself."""
    native = (unzipped["Disc"] / "resources" / "softroll_python.txt").is_file()
    run, rows = run_host(host, unzipped["Disc"], 0.01, 1, preload=False)
    if native:
        assert run.returncode == 0, run.stderr
        assert rows == [[0.0], [0.01]]
    else:
        assert run.returncode == 2 and rows == []
        assert "undefined symbol: " in run.stderr and "Py" in run.stderr.split("undefined symbol: ")[1], run.stderr
