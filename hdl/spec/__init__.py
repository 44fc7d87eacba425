"""Signal-free descriptions of the SoPC's IP cores (DESIGN.md decision 4).

Placeholder while the descriptions move here; see :mod:`hdl.spec.codegen`.
"""
