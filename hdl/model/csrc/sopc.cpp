// The SoPC as a composition of the native core models: see sopc.hpp.
#include "sopc.hpp"

#include <algorithm>
#include <stdexcept>

#include "dac.hpp"
#include "intc.hpp"
#include "link.hpp"
#include "qep.hpp"
#include "qep_tdm.hpp"
#include "sysid.hpp"
#include "timer.hpp"
#include "watchdog.hpp"

namespace omni {

// -- the cores by kind -----------------------------------------------------------------

namespace {

using Params = std::map<std::string, int64_t>;

int64_t param(const std::string& kind, const Params& p, const char* name) {
    auto it = p.find(name);
    if (it == p.end())
        throw std::invalid_argument("core kind '" + kind + "': parameter '" + name +
                                    "' missing");
    return it->second;
}

using Factory = std::unique_ptr<CoreModel> (*)(const std::string&, const Params&);

// kind (hdl.spec.soc.KINDS) -> the native model with the slot's parameters
const std::map<std::string, Factory>& kinds() {
    static const std::map<std::string, Factory> table = {
        {"sysid", [](const std::string& k, const Params& p) -> std::unique_ptr<CoreModel> {
             return std::make_unique<SysID>(param(k, p, "version"), param(k, p, "clock_hz"));
         }},
        {"interrupt_controller",
         [](const std::string& k, const Params& p) -> std::unique_ptr<CoreModel> {
             return std::make_unique<InterruptController>(param(k, p, "lines"));
         }},
        {"interval_timer",
         [](const std::string& k, const Params& p) -> std::unique_ptr<CoreModel> {
             return std::make_unique<IntervalTimer>(param(k, p, "period"));
         }},
        {"watchdog", [](const std::string& k, const Params& p) -> std::unique_ptr<CoreModel> {
             return std::make_unique<Watchdog>(param(k, p, "timeout"));
         }},
        {"dac", [](const std::string& k, const Params& p) -> std::unique_ptr<CoreModel> {
             return std::make_unique<DAC>(param(k, p, "channels"), param(k, p, "bipolar") != 0,
                                          param(k, p, "clock_hz"));
         }},
        {"qep", [](const std::string& k, const Params& p) -> std::unique_ptr<CoreModel> {
             if (p.count("tdm") && param(k, p, "tdm"))
                 return std::make_unique<QepTdmModel>(param(k, p, "channels"));
             return std::make_unique<QepModel>(param(k, p, "channels"));
         }},
        {"link", [](const std::string&, const Params&) -> std::unique_ptr<CoreModel> {
             return std::make_unique<LinkModel>();
         }},
    };
    return table;
}

}  // namespace

std::unique_ptr<CoreModel> make_core(const std::string& kind, const Params& params) {
    const auto& table = kinds();
    auto it = table.find(kind);
    if (it == table.end()) {
        std::string known;
        for (const auto& [name, _] : table) known += (known.empty() ? "" : ", ") + name;
        throw std::invalid_argument("no native model of core kind '" + kind + "'; kinds are " +
                                    known);
    }
    return it->second(kind, params);
}

// -- construction -------------------------------------------------------------------------

namespace {

void check(bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("SoPC description: " + what);
}

}  // namespace

SoPCModel::SoPCModel(const SystemDesc& desc) : desc_(desc) {
    const int n = int(desc.slots.size());
    auto slot_ok = [n](int s) { return s >= 0 && s < n; };
    const BusDesc& bus = desc.bus;
    check(bus.transfer_cycles >= 1 && bus.error_cycles >= 1,
          "bus transfer and error cycles must be >= 1");
    for (int s = 0; s < n; ++s) {
        const SlotDesc& d = desc.slots[s];
        Core c;
        c.model = make_core(d.kind, d.params);
        c.fast = c.model->has_pin_run();
        max_wait_ = std::max(max_wait_, c.model->max_wait());
        cores_.push_back(std::move(c));
        check(d.span >= 4 && d.span % 4 == 0 && d.base % d.span == 0 &&
                  uint64_t(d.base) + d.span <= (uint64_t(1) << 32),
              "slot '" + d.name + "': bad window");
        Window w{d.base, d.base + d.span, s, std::vector<bool>(d.span / 4, false)};
        for (int word : d.words) {
            check(word >= 0 && word < int(d.span / 4), "slot '" + d.name + "': register word " +
                                                            std::to_string(word) +
                                                            " outside its window");
            w.words[word] = true;
        }
        for (const Window& o : windows_)
            check(w.end <= o.base || o.end <= w.base, "slot '" + d.name + "' overlaps another");
        windows_.push_back(std::move(w));
        if (d.irq >= 0) {
            check(d.irq < 32, "slot '" + d.name + "': IRQ number must be 0..31");
            sources_.push_back({d.irq, s});
        }
    }
    std::sort(sources_.begin(), sources_.end());
    for (size_t i = 1; i < sources_.size(); ++i)
        check(sources_[i].first != sources_[i - 1].first, "duplicate IRQ numbers");
    for (const WireDesc& w : desc.connections)
        check(slot_ok(w.src_slot) && slot_ok(w.dst_slot) && w.src_wire >= 0 && w.dst_wire >= 0,
              "connection out of range");
    wire_val_.assign(desc.connections.size(), 0);
    check(desc.irq_sink == -1 || (slot_ok(desc.irq_sink) && desc.irq_sink_wire >= 0),
          "bad interrupt sink");
    for (const PortDesc& p : desc.inputs) {
        check(slot_ok(p.slot) && p.pin >= 0 && p.width >= 1 && p.width <= 32,
              "input port '" + p.name + "' out of range");
        in_core_.push_back(p.slot);
        in_pin_.push_back(p.pin);
    }
    for (const PortDesc& p : desc.outputs) {
        check(slot_ok(p.slot) && p.pin >= 0, "output port '" + p.name + "' out of range");
        out_core_.push_back(p.slot);
        out_pin_.push_back(p.pin);
    }
    propagate(true);
    for (size_t p = 0; p < out_core_.size(); ++p)
        out_val_.push_back(cores_[out_core_[p]].model->pin(out_pin_[p]));
    irq_ = cpu_irq();
    events_.reserve(64);
}

// -- synchronisation ---------------------------------------------------------------------------

void SoPCModel::sync(int core, int64_t cycle) {
    CoreModel& m = *cores_[core].model;
    const int64_t n = cycle - m.cycle;
    if (n > 0)
        m.tick(n);
    else if (n < 0)
        throw std::logic_error("internal: core '" + desc_.slots[core].name + "' is at cycle " +
                               std::to_string(m.cycle) + ", asked for " + std::to_string(cycle));
}

int64_t SoPCModel::next_of(int core) {
    Core& c = cores_[core];
    if (c.next == UNKNOWN) {
        // (next_event_bound may answer early, e.g. the QEP's while its input
        // pipelines move: the core is then brought up to that cycle and asked again)
        const int64_t e = c.model->next_event_bound(HORIZON);
        c.next = e == NEVER ? NEVER : c.model->cycle + e;
    }
    return c.next;
}

int64_t SoPCModel::earliest(int exclude) {
    int64_t best = NEVER;
    for (int c = 0; c < int(cores_.size()); ++c)
        if (c != exclude) best = std::min(best, next_of(c));
    return best;
}

// -- on-chip wires and pins ----------------------------------------------------------------------

bool SoPCModel::cpu_irq() const {
    if (desc_.irq_sink >= 0) return cores_[desc_.irq_sink].model->irq();
    for (const auto& [_, c] : sources_)
        if (cores_[c].model->irq()) return true;
    return false;
}

// Drive the wires from the sources' outputs (valid now: a core not brought up
// to now has no event in between); `force` drives them all. True if a wire
// changed.
bool SoPCModel::propagate(bool force) {
    bool changed = false;
    const int sink = desc_.irq_sink;
    if (sink >= 0) {
        uint32_t vector = 0;
        for (const auto& [line, c] : sources_)
            if (cores_[c].model->irq()) vector |= 1u << line;
        if (vector != vector_ || force) {
            sync(sink, cycle_);
            cores_[sink].model->set_wire(desc_.irq_sink_wire, vector);
            cores_[sink].next = UNKNOWN;
            changed |= vector != vector_;
            vector_ = vector;
        }
    }
    for (size_t i = 0; i < desc_.connections.size(); ++i) {
        const WireDesc& w = desc_.connections[i];
        const uint32_t v = cores_[w.src_slot].model->wire(w.src_wire);
        if (v != wire_val_[i] || force) {
            sync(w.dst_slot, cycle_);
            cores_[w.dst_slot].model->set_wire(w.dst_wire, v);
            cores_[w.dst_slot].next = UNKNOWN;
            changed |= v != wire_val_[i];
            wire_val_[i] = v;
        }
    }
    return changed;
}

// Bring up to now every core whose own event is due; drive the wires; record
// the output and irq changes. True if an output pin changed.
bool SoPCModel::settle() {
    const int64_t now = cycle_;
    for (int c = 0; c < int(cores_.size()); ++c) {
        if (next_of(c) <= now) {
            sync(c, now);
            cores_[c].next = UNKNOWN;
        }
    }
    // wires can chain (a wire into a core whose irq is a line of the sink)
    for (size_t round = 0; round <= desc_.connections.size() + 1; ++round)
        if (!propagate(false)) break;
    bool changed = false;
    for (size_t p = 0; p < out_core_.size(); ++p) {
        const uint32_t v = cores_[out_core_[p]].model->pin(out_pin_[p]);
        if (v != out_val_[p]) {
            out_val_[p] = v;
            events_.push_back({now, int32_t(p), v});
            changed = true;
        }
    }
    const bool irq = cpu_irq();
    if (irq != irq_) {
        irq_ = irq;
        events_.push_back({now, int32_t(out_core_.size()), uint32_t(irq)});
    }
    return changed;
}

size_t SoPCModel::apply_pins(const PinEvent* pins, size_t npins, size_t k) {
    const int64_t now = cycle_;
    while (k < npins && pins[k].cycle == now) {
        const int c = in_core_[pins[k].port];
        sync(c, now);
        cores_[c].model->set_pin(in_pin_[pins[k].port], pins[k].value);
        cores_[c].next = UNKNOWN;
        ++k;
    }
    return k;
}

// The fast path of the core whose pins the next events drive, over their run
// up to the next event of any other core; returns the cycle reached (now if
// it could not take the next event) and moves *k past the events it applied.
int64_t SoPCModel::edges(int64_t end, const PinEvent* pins, size_t npins, size_t* k) {
    const int owner = in_core_[pins[*k].port];
    Core& core = cores_[owner];
    if (!core.fast) return cycle_;
    if (run_pins_ != pins || *k >= run_end_) {     // (a run is one owner's)
        size_t j = *k;
        while (j < npins && in_core_[pins[j].port] == owner) ++j;
        run_pins_ = pins;
        run_end_ = j;
    }
    int64_t limit = std::min(end, earliest(owner));
    if (run_end_ < npins) limit = std::min(limit, pins[run_end_].cycle);
    if (pins[*k].cycle >= limit) return cycle_;
    sync(owner, cycle_);
    const size_t k0 = *k;
    *k = core.model->take_pin_run(pins, k0, run_end_, in_pin_.data(), limit);
    fast_stats.calls += 1;
    fast_stats.events += int64_t(*k - k0);
    fast_stats.refused += *k == k0;
    const int64_t at = core.model->cycle;
    if (at > cycle_) core.next = UNKNOWN;
    return at;
}

// Flattened: edges, settle, propagate, apply_pins, next_of, earliest and sync are
// inlined into the event loop (the cores' own models stay virtual calls): ~15 % fewer
// instructions around the QEP's fast path on the rose (callgrind).
[[gnu::flatten]]
Stop SoPCModel::run(int64_t end, const PinEvent* pins, size_t npins, bool stop_on_irq,
                    bool stop_on_output, size_t* kp) {
    size_t k = apply_pins(pins, npins, 0);
    run_pins_ = nullptr;
    Stop reason = Stop::DONE;
    while (cycle_ < end) {
        int64_t t = cycle_;
        if (fast_edges && k < npins && !(stop_on_irq && irq_)) t = edges(end, pins, npins, &k);
        if (t == cycle_) {
            t = end;
            if (k < npins && pins[k].cycle < t) t = pins[k].cycle;
            t = std::min(t, earliest());
            if (stop_on_irq && irq_) t = cycle_ + 1;
            if (t <= cycle_) t = cycle_ + 1;
        }
        cycle_ = t;
        const bool changed = settle();
        if (stop_on_irq && irq_) {
            reason = Stop::IRQ;
            break;
        }
        if (stop_on_output && changed) {
            reason = Stop::OUTPUT;
            break;
        }
        if (cycle_ < end) k = apply_pins(pins, npins, k);  // the end cycle's pins: the next operation's
    }
    *kp = k;
    return reason;
}

// -- the host port -----------------------------------------------------------------------------------

AdvanceResult SoPCModel::advance(int64_t n, const PinEvent* pins, size_t npins,
                                 bool stop_on_irq, bool stop_on_output) {
    if (n <= 0) return {0, Stop::DONE, 0};
    const int64_t start = cycle_;
    size_t k = 0;
    const Stop reason = run(start + n, pins, npins, stop_on_irq, stop_on_output, &k);
    return {cycle_ - start, reason, k};
}

BusResult SoPCModel::transfer(bool write, int64_t address, uint32_t data, unsigned byteenable,
                              const PinEvent* pins, size_t npins) {
    const int64_t start = cycle_;
    const BusDesc& bus = desc_.bus;
    const Window* win = nullptr;
    for (const Window& w : windows_)
        if (w.base <= address && address < int64_t(w.end)) {
            win = &w;
            break;
        }
    uint32_t rdata = 0, resp;
    int cycles;
    size_t k = 0;
    if (!win) {
        resp = bus.decodeerror;
        cycles = bus.error_cycles;
    } else {
        const int word = int((address - win->base) >> 2);
        // the agent's waitrequest: the transfer samples `wait` cycles on (the pins
        // of those cycles are applied on time)
        sync(win->core, start);
        CoreModel& m = *cores_[win->core].model;
        const int64_t wait = m.wait(write, word);
        if (wait > 0) {
            run(start + wait, pins, npins, false, false, &k);
            sync(win->core, cycle_);
        }
        cycles = bus.transfer_cycles + int(wait);
        if (!win->words[word]) {
            resp = bus.slverr;
        } else {
            resp = bus.okay;
            if (write) {
                m.write(word, data, byteenable & 0xF);
                cores_[win->core].next = UNKNOWN;
            } else {
                rdata = m.read(word);
            }
        }
    }
    size_t k2 = 0;
    run(start + cycles, pins + k, npins - k, false, false, &k2);
    k += k2;
    if (record_transfers)
        transfers.push_back({start, cycles, write, uint32_t(address), write ? data : rdata, resp});
    return {rdata, resp, cycles, k};
}

BusResult SoPCModel::read(uint32_t address, const PinEvent* pins, size_t npins) {
    return transfer(false, address, 0, 0xF, pins, npins);
}

BusResult SoPCModel::write(uint32_t address, uint32_t data, unsigned byteenable,
                           const PinEvent* pins, size_t npins) {
    return transfer(true, address, data, byteenable, pins, npins);
}

uint32_t SoPCModel::peek(int64_t address) {
    for (const Window& w : windows_) {
        if (w.base <= address && address < int64_t(w.end)) {
            const int word = int((address - w.base) >> 2);
            if (!w.words[word]) return 0;
            sync(w.core, cycle_);
            return cores_[w.core].model->read(word);
        }
    }
    return 0;
}

void SoPCModel::take_output_events(std::vector<OutputEvent>& into) {
    into.clear();
    into.swap(events_);
}

size_t SoPCModel::check_pins(const PinEvent* pins, size_t npins) const {
    int64_t last = cycle_;
    for (size_t i = 0; i < npins; ++i) {
        const PinEvent& e = pins[i];
        if (e.port < 0 || e.port >= n_inputs() || e.cycle < last) return i;
        const int w = desc_.inputs[e.port].width;
        if (w < 32 && e.value >> w) return i;
        last = e.cycle;
    }
    return npins;
}

}  // namespace omni
