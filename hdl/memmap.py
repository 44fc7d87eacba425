"""Compatibility: the memory map data model lives in :mod:`hdl.spec.memmap`,
its exports (``system.h``, JSON, reference, SVD, SystemRDL, ``_hw.tcl``) in
:mod:`hdl.export`."""

from .spec.memmap import (FieldDesc, RegisterDesc, ArrayDesc, PeripheralDesc, MemoryMap,
                          FORMAT_VERSION)

__all__ = ["FieldDesc", "RegisterDesc", "ArrayDesc", "PeripheralDesc", "MemoryMap",
           "FORMAT_VERSION"]
