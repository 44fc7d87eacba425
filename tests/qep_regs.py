"""QEP register helpers shared by the Amaranth and the cocotb QEP tests:
every offset and field comes from the memory map."""

from hdl.model import qep as L
from hdl.sopc import memory_map

MM = memory_map()
QMAP = MM["qep"]
#: interrupt source name -> bit
F = {name: 1 << i for i, name in enumerate(L.FLAGS)}
#: (A, B) of the quarter states 0..3 for positive rotation
FWD = [(0, 0), (1, 0), (1, 1), (0, 1)]


def woff(reg, ch=None):
    """Word offset in the QEP window of a register, from the memory map."""
    name = reg if ch is None else f"ch{ch}_{reg}"
    return (QMAP.addr(name) - QMAP.base) >> 2


def ctrl(**fields):
    """A channel ``ctrl`` value from field values."""
    v = 0
    for name, value in fields.items():
        f = MM.field("qep", "ch0_ctrl", name)
        v |= (value << f.shift) & f.mask
    return v


def signed(reg, word):
    """What a signed one-field channel register's ``word`` holds, sign-extended
    from its field's width in the memory map (``pos`` 32 bits, ``ut_delta`` 24)."""
    f = MM.field("qep", f"ch0_{reg}", "value")
    v = (word >> f.shift) & ((1 << f.width) - 1)
    return v - (1 << f.width) if v >> (f.width - 1) else v


#: the channel registers a random test writes
WRITABLE = ["ctrl", "load", "max", "flags", "irq_en", "irq_force", "cmd", "ut_period",
            "wd_timeout"]


def random_pins(rng, set_pins, channels):
    """A random change of each channel's pins (glitches, A and B together)."""
    for k in range(channels):
        r = rng.random()
        if r < 0.22:
            set_pins(k, a=rng.getrandbits(1))
        elif r < 0.44:
            set_pins(k, b=rng.getrandbits(1))
        elif r < 0.5:
            set_pins(k, index=rng.getrandbits(1))
        elif r < 0.55:
            set_pins(k, a=rng.getrandbits(1), b=rng.getrandbits(1))


def random_write(rng):
    """``(register, value, byteenable)`` of a random write of a channel register:
    every ctrl field, short and long periods and time-outs (the widest too)."""
    name = rng.choice(WRITABLE)
    if name == "ctrl":
        v = ctrl(mode=rng.randrange(4), inv=rng.getrandbits(1),
                 idx_edge=rng.getrandbits(1), idx_rst=rng.randrange(4),
                 max_en=rng.getrandbits(1), filt=rng.choice([0, 1, 2, 3]),
                 ccps=rng.randrange(8), upps=rng.choice([0, 1, 2, 3, rng.randrange(16)]))
    elif name == "ut_period":
        v = rng.choice([0, rng.randrange(1, 8), rng.randrange(8, 60), 3000])
    elif name == "wd_timeout":
        v = rng.choice([0, rng.randrange(1, 8), rng.randrange(8, 90), (1 << L.WD_W) - 1])
    elif name == "max":
        v = rng.randrange(64)
    else:
        v = rng.getrandbits(32)
    return name, v, rng.choice([0xF, 0xF, 0x1, 0x2, 0xC])
