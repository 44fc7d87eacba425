"""Golden models of the IP cores, exact to the cycle for every register-visible
state and pin. They import no Amaranth, and the ``model`` co-simulation
backend composes them into a model of the whole SoPC.

The models of the sysid, intc, timer, watchdog, DAC and QEP cores are native
(C++ in ``hdl/model/csrc/``, the extension :mod:`hdl.model._cores`); their
modules here are thin Python classes over the native ones. The composition
of the SoPC (the ``model`` backend, :mod:`cosim.model_backend`) is native too
(``csrc/sopc.cpp``).
"""

#: byteenable (0..15) -> 32-bit mask of the enabled byte lanes
_LANE_MASKS = tuple(sum(0xFF << (8 * i) for i in range(4) if be >> i & 1) for be in range(16))


def lanes(byteenable, shift=0, width=32):
    """The bits of a ``width``-bit field at ``shift`` whose byte lanes
    ``byteenable`` enables (the whole 32-bit word by default)."""
    return (_LANE_MASKS[byteenable & 0xF] >> shift) & ((1 << width) - 1)


class NativeModel:
    """Mixin of the Python classes over a native model (:mod:`hdl.model._cores`):
    ``copy.copy`` and ``copy.deepcopy`` give an independent model of the same
    class in the same state (through the native copy constructor)."""

    __slots__ = ()

    def __copy__(self):
        cls = type(self)
        native = next(c for c in cls.__mro__ if c.__module__ == "hdl.model._cores")
        new = cls.__new__(cls)
        native.__init__(new, self)
        return new

    def __deepcopy__(self, memo):
        return self.__copy__()
