"""Native parts of omnisopc, built by ``pip install``.

Two pybind11 extensions, compiled with the same flags:

* ``hdl.model._cores`` (``hdl/model/csrc/``): the cycle-exact golden models
  of the IP cores and their composition into the SoPC (the ``model``
  backend), for the backends and the tests;
* ``cosim._engine`` (``cosim/csrc/engine/``): the plant, the encoders, the
  DAC board and the co-simulation engine, which embeds the same core models.

(:data:`EXTENSIONS`; the Python bindings of each compile as one unit, see
:class:`build_ext`.) Beside them, a plain C shared library, loaded with
ctypes: the control code in C (``firmware/c/``, built by
:func:`firmware.c.build.build`, the host's C compiler, C99).

The register layout the C++ reads is generated at build time from the core
descriptions (:mod:`hdl.spec`, pure Python) into ``layout.hpp``; nothing of it
is typed in C++.

Floating point: ``-ffp-contract=off`` and no fast-math, so that every
expression is evaluated as written, one IEEE operation at a time, exactly as
the Python reference code evaluates it.
"""

import importlib.util
import os
import sys
from pathlib import Path

from pybind11.setup_helpers import ParallelCompile, Pybind11Extension, build_ext as _build_ext
from setuptools import setup

ROOT = Path(__file__).parent.resolve()
GEN = Path("build") / "gen"
CXXFLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fvisibility=hidden",
            "-Wall", "-Wno-unused-function"]


def _cpp(folder):
    return sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / folder).glob("*.cpp"))


def _is_binding(path):
    name = Path(path).name
    return name.startswith("bind_") or name == "module.cpp"


def _unity(name):
    """The generated translation unit that holds an extension's Python bindings."""
    return (GEN / f"{name.replace('.', '_')}_bindings.cpp").as_posix()


# extension -> (its folder, folders whose core sources it also compiles in)
EXTENSIONS = {
    "hdl.model._cores": ("hdl/model/csrc", ()),
    # the engine holds the SoPC model directly: the core models again
    "cosim._engine": ("cosim/csrc/engine", ("hdl/model/csrc",)),
}


class build_ext(_build_ext):
    """Generate the layout header from the core descriptions and the bindings'
    unity sources, then compile.

    Each extension's pybind11 bindings (``bind_*.cpp``, ``module.cpp``) are
    compiled as one translation unit that includes them all: the pybind11
    headers are parsed once instead of once per file (a binding file costs
    ~20 s of g++ at -O2, nearly all of it those headers; one unit of seven of
    them ~45 s). The other sources compile one by one, in parallel."""

    def run(self):
        sys.path.insert(0, str(ROOT))
        try:
            from hdl.spec.codegen import write_cpp_headers
        finally:
            sys.path.pop(0)
        write_cpp_headers(ROOT / GEN)
        for name, (folder, _) in EXTENSIONS.items():
            text = "".join(f'#include "{p}"\n' for p in _cpp(folder) if _is_binding(p))
            path = ROOT / _unity(name)
            if not path.exists() or path.read_text() != text:
                path.write_text(text)
        super().run()
        # the C firmware (ctypes, no Python API): beside its sources in place,
        # else into the build tree the package is installed from
        dest = ROOT / "firmware" / "c" if self.inplace else \
            Path(self.build_lib) / "firmware" / "c"
        _c_firmware_build().build(dest, src=ROOT / "firmware" / "c")


def _c_firmware_build():
    """``firmware/c/build.py`` loaded on its own (standard library only: the
    package's ``__init__`` needs numpy, which a fresh build does not have yet)."""
    spec = importlib.util.spec_from_file_location("_omnifw_build",
                                                  ROOT / "firmware" / "c" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ext(name):
    folder, extra = EXTENSIONS[name]
    own = _cpp(folder)
    sources = [p for p in own if not _is_binding(p)] + \
        [p for d in extra for p in _cpp(d) if not _is_binding(p)] + [_unity(name)]
    return Pybind11Extension(name, sources, cxx_std=17,
                             include_dirs=[".", str(GEN), "hdl/model/csrc", "cosim/csrc/engine"],
                             extra_compile_args=CXXFLAGS,
                             depends=[str(GEN / "layout.hpp")] +
                                     [p for p in own if _is_binding(p)] +
                                     [str(p.relative_to(ROOT)) for d in
                                      ("hdl/model/csrc", "cosim/csrc/engine")
                                      for p in (ROOT / d).glob("*.hpp")] +
                                     ["firmware/c/platform.h"])


# compile the translation units of an extension in parallel (one per core;
# OMNISOPC_BUILD_JOBS overrides)
ParallelCompile("OMNISOPC_BUILD_JOBS", default=os.cpu_count() or 1).install()

setup(ext_modules=[_ext(name) for name in EXTENSIONS], cmdclass={"build_ext": build_ext})
