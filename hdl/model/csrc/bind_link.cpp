// hdl.model._cores.Link (hdl/model/csrc/link.hpp).
#include "bind_core.hpp"
#include "link.hpp"

void bind_link(pybind11::module_& m) {
    using omni::LinkModel;
    namespace lay = layout::link;
    auto c = omni::bind_core<LinkModel>(m, "Link", "Native model of the link core");
    c.def(pybind11::init<>());
    // the stream pins by their names in the description (hdl.spec.link)
    auto in_pin = [&c](const char* name, int index) {
        c.def_property(
            name, [index](const LinkModel& l) { return l.pin(index); },
            [index](LinkModel& l, uint32_t v) { l.set_pin(index, v); }, "Input pin.");
    };
    in_pin("rx_data", lay::PIN_RX_DATA);
    in_pin("rx_valid", lay::PIN_RX_VALID);
    in_pin("rx_last", lay::PIN_RX_LAST);
    in_pin("rx_err", lay::PIN_RX_ERR);
    for (auto [name, index] : {std::pair{"tx_data", lay::PIN_TX_DATA},
                               std::pair{"tx_valid", lay::PIN_TX_VALID},
                               std::pair{"tx_last", lay::PIN_TX_LAST}})
        c.def_property_readonly(
            name, [index = index](const LinkModel& l) { return l.pin(index); }, "Output pin.");
}
