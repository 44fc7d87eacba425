// Python side of plant.hpp, for the bindings that take a cosim.plant.PlantParams.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "plant.hpp"

namespace cosim {

//! A cosim.plant.PlantParams read attribute by attribute (the dataclass has
//! validated them; nothing is checked again).
PlantParams plant_params_from(const pybind11::handle& params);

using Array = pybind11::array_t<double, pybind11::array::c_style | pybind11::array::forcecast>;

//! A plant state from a 1-D array of N_STATES floats (ValueError naming the shape otherwise).
State state_from(const Array& x);

//! A plant state as a new 1-D float array.
pybind11::array_t<double> to_array(const State& s);

}  // namespace cosim

//! cosim._engine.Plant
void bind_plant(pybind11::module_& m);
