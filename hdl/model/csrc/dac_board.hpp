// The DAC board's latches (docs/dac.md, hdl/dac.py "Board circuit assumed"),
// the one model of them: fed with the DAC core's pin changes, it keeps the
// first-rank (staged) and converter codes and records a latch event
// (cycle, channel, code) for every channel at each rising edge of ldac.
//
// * one shared data bus `data` (pin data);
// * per channel a transparent first-rank latch (74HCT573): while le[c] is
//   high it follows the bus, it holds when le[c] falls;
// * all second ranks (74HCT574) clock together on the rising edge of `ldac`:
//   every converter takes its first rank's code at that edge.
//
// A pin change is (cycle, port, value), port = layout::dac::PIN_<NAME>, the
// cycle being the number of clock edges after which the pin reads `value`
// (the convention of the backends' output events).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "dac.hpp"
#include "layout.hpp"

namespace omni {

class DACBoard {
public:
    struct LatchEvent {
        int64_t cycle;
        int channel;
        uint32_t code;
    };

    int channels;
    uint32_t data = 0, le = 0, ldac = 0;                // the pins as last seen
    uint32_t staged[layout::dac::MAX_CHANNELS] = {};  // first ranks
    uint32_t codes[layout::dac::MAX_CHANNELS] = {};   // second ranks: the converters' codes
    std::vector<LatchEvent> latch_events;

    // both ranks hold the 0 V code at power-up, as the DAC core's out/staged
    DACBoard(int64_t n_channels, bool bipolar) {
        if (n_channels < 1 || n_channels > layout::dac::MAX_CHANNELS)
            throw std::invalid_argument("DAC board channels must be an integer in 1.." +
                                        std::to_string(layout::dac::MAX_CHANNELS) + ", not " +
                                        std::to_string(n_channels));
        channels = int(n_channels);
        for (int c = 0; c < channels; ++c) staged[c] = codes[c] = dac_zero_code(bipolar);
    }

    // One pin change. Returns true at a rising edge of ldac (the converter
    // codes were loaded); other ports are ignored.
    bool on_pin(int64_t cycle, int port, uint32_t value) {
        switch (port) {
            case layout::dac::PIN_DATA: data = value; break;
            case layout::dac::PIN_LE: le = value; break;
            case layout::dac::PIN_LDAC: {
                const bool rising = value && !ldac;
                ldac = value;
                if (!rising) return false;
                for (int c = 0; c < channels; ++c) {
                    codes[c] = staged[c];
                    latch_events.push_back({cycle, c, codes[c]});
                }
                return true;
            }
            default: return false;
        }
        for (int c = 0; c < channels; ++c)  // transparent while le[c] is high
            if (le >> c & 1) staged[c] = data;
        return false;
    }

    // The pins as they read after `cycle` edges: the changed ones are applied
    // in pin order (data, le, ldac). Returns true at a rising edge of ldac.
    bool sample(int64_t cycle, uint32_t data_now, uint32_t le_now, uint32_t ldac_now) {
        if (data_now != data) on_pin(cycle, layout::dac::PIN_DATA, data_now);
        if (le_now != le) on_pin(cycle, layout::dac::PIN_LE, le_now);
        return ldac_now != ldac && on_pin(cycle, layout::dac::PIN_LDAC, ldac_now);
    }
};

}  // namespace omni
