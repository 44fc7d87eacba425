// The SoPC description from Python (pybind11): SystemDesc from the plain dict
// of cosim.model_backend.native_description (hdl.spec.soc.System.plain plus
// the bus timing), for the bindings that build a SoPCModel (bind_sopc.cpp and
// the co-simulation engine's).
#pragma once

#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "sopc.hpp"

namespace omni {

namespace py = pybind11;

template <class T>
inline T desc_get(const py::dict& d, const char* key) {
    if (!d.contains(key))
        throw py::value_error(std::string("SoPC description: key '") + key + "' missing");
    return d[key].cast<T>();
}

inline std::vector<PortDesc> desc_ports(const py::list& l) {
    std::vector<PortDesc> out;
    for (py::handle h : l) {
        auto t = h.cast<std::tuple<std::string, int, int, int>>();
        out.push_back({std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t)});
    }
    return out;
}

inline SystemDesc system_desc(const py::dict& d) {
    SystemDesc s;
    for (py::handle h : desc_get<py::list>(d, "slots")) {
        py::dict sd = h.cast<py::dict>();
        SlotDesc slot;
        slot.name = desc_get<std::string>(sd, "name");
        slot.kind = desc_get<std::string>(sd, "kind");
        slot.base = desc_get<uint32_t>(sd, "base");
        slot.span = desc_get<uint32_t>(sd, "span");
        slot.words = desc_get<std::vector<int>>(sd, "words");
        slot.params = desc_get<std::map<std::string, int64_t>>(sd, "params");
        py::object irq = sd.contains("irq") ? py::object(sd["irq"]) : py::object(py::none());
        slot.irq = irq.is_none() ? -1 : irq.cast<int>();
        s.slots.push_back(std::move(slot));
    }
    for (py::handle h : desc_get<py::list>(d, "connections")) {
        auto t = h.cast<std::tuple<int, int, int, int>>();
        s.connections.push_back(
            {std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t)});
    }
    py::object sink = d.contains("irq_sink") ? py::object(d["irq_sink"]) : py::object(py::none());
    if (!sink.is_none()) {
        auto t = sink.cast<std::tuple<int, int>>();
        s.irq_sink = std::get<0>(t);
        s.irq_sink_wire = std::get<1>(t);
    }
    s.inputs = desc_ports(desc_get<py::list>(d, "inputs"));
    s.outputs = desc_ports(desc_get<py::list>(d, "outputs"));
    py::dict bus = desc_get<py::dict>(d, "bus");
    s.bus.transfer_cycles = desc_get<int>(bus, "transfer_cycles");
    s.bus.error_cycles = desc_get<int>(bus, "error_cycles");
    s.bus.okay = desc_get<uint32_t>(bus, "okay");
    s.bus.slverr = desc_get<uint32_t>(bus, "slverr");
    s.bus.decodeerror = desc_get<uint32_t>(bus, "decodeerror");
    return s;
}

}  // namespace omni
