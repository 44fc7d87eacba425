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
