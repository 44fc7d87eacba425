"""Native parts of omnisopc, built by ``pip install``.

Two pybind11 extensions, compiled with the same flags:

* ``hdl.model._cores`` (``hdl/model/csrc/``): the cycle-exact golden models
  of the IP cores and their composition into the SoPC (the ``model``
  backend), for the backends and the tests;
* ``cosim._engine`` (``cosim/csrc/engine/``): the plant, the encoders, the
  DAC board and the co-simulation engine, which embeds the same core models.

The register layout the C++ reads is generated at build time from the core
descriptions (:mod:`hdl.spec`, pure Python) into ``layout.hpp``; nothing of it
is typed in C++.

Floating point: ``-ffp-contract=off`` and no fast-math, so that every
expression is evaluated as written, one IEEE operation at a time, exactly as
the Python reference code evaluates it.
"""

import os
import sys
from pathlib import Path

from pybind11.setup_helpers import ParallelCompile, Pybind11Extension, build_ext as _build_ext
from setuptools import setup

ROOT = Path(__file__).parent.resolve()
GEN = Path("build") / "gen"
CXXFLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fvisibility=hidden",
            "-Wall", "-Wno-unused-function"]


def _sources(folder, *, bindings=True):
    """The C++ sources of ``folder``; without its Python bindings (``bind_*``,
    ``module.cpp``) when another extension compiles them in."""
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / folder).glob("*.cpp")
                  if bindings or not (p.name.startswith("bind_") or p.name == "module.cpp"))


class build_ext(_build_ext):
    """Generate the layout header from the core descriptions, then compile."""

    def run(self):
        sys.path.insert(0, str(ROOT))
        try:
            from hdl.spec.codegen import write_cpp_headers
        finally:
            sys.path.pop(0)
        write_cpp_headers(ROOT / GEN)
        super().run()


def _ext(name, folder, *extra):
    return Pybind11Extension(name, _sources(folder) + [s for d in extra for s in
                                                         _sources(d, bindings=False)],
                             cxx_std=17,
                             include_dirs=[str(GEN), "hdl/model/csrc", "cosim/csrc/engine"],
                             extra_compile_args=CXXFLAGS,
                             depends=[str(GEN / "layout.hpp")] +
                                     [str(p.relative_to(ROOT)) for d in
                                      ("hdl/model/csrc", "cosim/csrc/engine")
                                      for p in (ROOT / d).glob("*.hpp")])


# compile the translation units of an extension in parallel (one per core;
# OMNISOPC_BUILD_JOBS overrides)
ParallelCompile("OMNISOPC_BUILD_JOBS", default=os.cpu_count() or 1).install()

setup(ext_modules=[_ext("hdl.model._cores", "hdl/model/csrc"),
                   # the engine holds the SoPC model directly: the core models again
                   _ext("cosim._engine", "cosim/csrc/engine", "hdl/model/csrc")],
      cmdclass={"build_ext": build_ext})
