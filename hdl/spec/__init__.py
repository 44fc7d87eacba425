"""Signal-free descriptions of the SoPC's IP cores (DESIGN.md decision 4).

One module per IP core (``describe(**params) -> Core``), the SoPC as data
(:mod:`hdl.spec.soc`), its memory map (:mod:`hdl.spec.memmap`). The RTL
(:mod:`hdl.regs`, :mod:`hdl.peripheral`, :mod:`hdl.sopc`), the native
models (:mod:`hdl.spec.codegen`), the firmware and every export
(:mod:`hdl.export`) read them.
"""
