// cosim._engine: plant, encoders, DAC board and the co-simulation engine.
#include <pybind11/pybind11.h>

namespace py = pybind11;

PYBIND11_MODULE(_engine, m) {
    m.doc() = "Native plant, encoders and co-simulation engine of omnisopc";
}
