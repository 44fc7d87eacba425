// Python binding of plant.hpp: cosim._engine.Plant(params).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>

#include "bind_plant.hpp"

namespace py = pybind11;

using cosim::Array;

namespace {

using cosim::N_STATES;
using cosim::State;

double num(const py::handle& obj, const char* name) {
    return py::cast<double>(obj.attr(name));
}

bool is_int(const py::handle& obj, const char* name) {
    py::object v = obj.attr(name);
    return PyLong_Check(v.ptr()) && !PyBool_Check(v.ptr());
}


std::string shape_of(const Array& a) {
    // as Python prints a shape tuple: (12,) or (3, 4)
    std::string out = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i)
        out += (i ? ", " : "") + std::to_string(a.shape(i));
    return out + (a.ndim() == 1 ? ",)" : ")");
}

const double* voltages_from(const Array& u) {
    if (u.ndim() != 1 || u.shape(0) != 3)
        throw py::value_error("plant voltages of shape " + shape_of(u) + ", expected (3,)");
    return u.data();
}

}  // namespace

cosim::State cosim::state_from(const Array& x) {
    if (x.ndim() != 1 || x.shape(0) != N_STATES)
        throw py::value_error("plant state of shape " + shape_of(x) + ", expected (12,)");
    cosim::State s;
    const double* d = x.data();
    for (int i = 0; i < N_STATES; ++i) s[i] = d[i];
    return s;
}

py::array_t<double> cosim::to_array(const cosim::State& s) {
    py::array_t<double> out(N_STATES);
    double* d = out.mutable_data();
    for (int i = 0; i < N_STATES; ++i) d[i] = s[i];
    return out;
}


cosim::PlantParams cosim::plant_params_from(const py::handle& obj) {
    cosim::PlantParams p;
    p.L = num(obj, "L");
    p.R = num(obj, "R");
    p.m = num(obj, "m");
    p.J = num(obj, "J");
    p.alpha = num(obj, "alpha");
    p.beta = num(obj, "beta");
    p.friction_w = num(obj, "friction_w");
    p.friction_t = num(obj, "friction_t");
    p.friction_w_is_int = is_int(obj, "friction_w");
    p.friction_t_is_int = is_int(obj, "friction_t");
    p.coulomb = py::cast<std::string>(obj.attr("friction_model")) == "coulomb";
    p.friction_v_eps = num(obj, "friction_v_eps");
    for (const py::handle e : obj.attr("payload")) {
        py::object J = e.attr("J");
        p.payload.push_back({num(e, "t"), num(e, "m"), J.is_none() ? 0.0 : py::cast<double>(J),
                             !J.is_none()});
    }
    p.g = num(obj, "g");
    p.slip = py::bool_(obj.attr("slip"));  // Python truth, as `if not params.slip`
    p.mu_traction = num(obj, "mu_traction");
    p.wheel_mass = num(obj, "wheel_mass");
    p.slip_stiffness = num(obj, "slip_stiffness");
    p.max_substep = num(obj, "max_substep");
    for (const py::handle s : obj.attr("stall"))
        p.stall.push_back({num(s, "t"), py::cast<int>(s.attr("wheel"))});
    return p;
}

void bind_plant(py::module_& m) {
    py::class_<cosim::PlantParams>(m, "Plant", R"doc(
The robot plant of :mod:`cosim.plant` in C++, bit-identical to its ``f`` and
``step``.

Parameters
----------
params : cosim.plant.PlantParams
    Read once, attribute by attribute (the dataclass validates them).
)doc")
        .def(py::init(&cosim::plant_params_from), py::arg("params"))
        .def(
            "f",
            [](const cosim::PlantParams& p, double t, const Array& x, const Array& u) {
                return cosim::to_array(cosim::f(t, cosim::state_from(x), voltages_from(u), p));
            },
            py::arg("t"), py::arg("x"), py::arg("u"),
            "As :func:`cosim.plant.f` ``(t, x, u, params)``: the state derivative, shape (12,).")
        .def(
            "step",
            [](const cosim::PlantParams& p, const Array& x, const Array& u, double t,
               const py::object& dt) {
                const double h = py::cast<double>(dt);
                if (!(h > 0.0))
                    throw py::value_error("step dt " + std::string(py::repr(dt)) +
                                          ", expected > 0 s");
                return cosim::to_array(cosim::step(cosim::state_from(x), voltages_from(u), t, h, p));
            },
            py::arg("x"), py::arg("u"), py::arg("t"), py::arg("dt"),
            "As :func:`cosim.plant.step` ``(x, u, t, dt, params)``: the state at ``t + dt``, "
            "shape (12,).");
}
