"""A wheel built from the repository is complete: installed into a fresh virtual
environment it co-simulates on the model and verilator backends from outside
the checkout, with the build caches in the user cache folder and nothing
written into the installed package.

The environment gets the already-installed third-party packages of the
test venv through a plain path entry (its ``.pth`` hooks, among them the
editable install of this checkout, are not run), so only the wheel provides
``omnisopc``; nothing is downloaded.
"""

import fcntl
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _wheel(tmp_path_factory):
    """The wheel, built once per test session: pytest-xdist workers share it
    (two builds in one source tree at once collide in its build/ folder)."""
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent                          # this session's, common to the workers
    wheels = shared / "omnisopc-wheel"
    with open(shared / "omnisopc-wheel.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        found = sorted(wheels.glob("omnisopc-*.whl"))
        if not found:
            subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                            "-q", "-w", str(wheels), str(ROOT)], check=True, cwd=shared,
                           env=dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1"))
            found = sorted(wheels.glob("omnisopc-*.whl"))
    (wheel,) = found
    return wheel


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    wheel = _wheel(tmp_path_factory)
    env_dir = tmp / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    # third-party packages from the test venv, without its .pth hooks
    (Path(site) / "zz_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "-q", str(wheel)], check=True,
                   env=dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1"))
    return env_dir, Path(site), tmp


def _run(env_dir, tmp, *args):
    work = tmp / "elsewhere"
    work.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["OMNISOPC_CACHE"] = str(tmp / "cache")
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env['PATH']}"
    return subprocess.run([str(env_dir / "bin" / "omnisopc"), *args], cwd=work, env=env,
                          capture_output=True, text=True, timeout=1200)


@pytest.mark.slow
def test_wheel_contents_and_version(installed):
    env_dir, site, tmp = installed
    pkg = site / "cosim"
    assert (pkg / "csrc" / "harness.cpp").is_file()
    assert list((site / "hdl" / "model").glob("_cores*.so"))
    assert list(pkg.glob("_engine*.so"))
    assert sorted(p.stem for p in (pkg / "scenarios").glob("*.toml")) == \
        ["archimedes", "limacon", "point", "rose", "rose4"]
    lic = list(site.glob("omnisopc-*.dist-info/licenses/LICENSE"))
    assert lic and "BSD 2-Clause" in lic[0].read_text()
    r = _run(env_dir, tmp, "--version")
    assert r.returncode == 0 and r.stdout.startswith("omnisopc "), r.stderr
    # it is the wheel that runs, not this checkout
    py = env_dir / "bin" / "python"
    where = subprocess.run([str(py), "-c", "import cosim; print(cosim.__file__)"],
                           capture_output=True, text=True, cwd=tmp).stdout
    assert str(site) in where and str(ROOT) not in where


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["model", "verilator"])
def test_wheel_cosimulates(installed, backend):
    env_dir, site, tmp = installed
    before = {p for p in site.rglob("*")}
    out = tmp / f"run-{backend}"
    r = _run(env_dir, tmp, "run", "archimedes", "--backend", backend, "--duration", "0.02",
             "--no-ideal", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "metrics.json").is_file() and (out / "telemetry.npz").is_file()
    assert f"backend {backend}" in r.stdout
    assert {p for p in site.rglob("*") if "__pycache__" not in p.parts} <= before, \
        "the run wrote into the installed package"
    if backend == "verilator":
        assert any((tmp / "cache" / "verilator").iterdir()), "no Verilator build in the cache"
