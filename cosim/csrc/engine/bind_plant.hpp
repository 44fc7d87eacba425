// Python side of plant.hpp, for the bindings that take a cosim.plant.PlantParams.
#pragma once

#include <pybind11/pybind11.h>

#include "plant.hpp"

namespace cosim {

//! A cosim.plant.PlantParams read attribute by attribute (the dataclass has
//! validated them; nothing is checked again).
PlantParams plant_params_from(const pybind11::handle& params);

}  // namespace cosim

//! cosim._engine.Plant
void bind_plant(pybind11::module_& m);
