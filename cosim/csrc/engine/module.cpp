// cosim._engine: plant, encoders, DAC board and the co-simulation engine.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_plant(py::module_& m);  // bind_plant.hpp
void bind_encoder(py::module_& m);
void bind_engine(py::module_& m);

PYBIND11_MODULE(_engine, m) {
    m.doc() = "Native plant, encoders and co-simulation engine of omnisopc";
    bind_plant(m);
    bind_encoder(m);
    bind_engine(m);
}
