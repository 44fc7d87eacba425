"""Calibrate the cost model on the compiled control job: the C firmware
(``firmware/c/``) cross-compiled, run in an instruction-set emulator on
recorded inputs, every executed instruction priced on the Nios II/f + FPH2
table of :mod:`firmware.cost`.

Usage::

    make calibrate                      # writes firmware/calibration.json
    python -m firmware.c.calibrate --check   # re-derive its check subset

What runs
---------
* **The code.** ``firmware/c/*.c`` (the host library's sources, unchanged)
  and ``target.c`` (a bump allocator, string functions, ``errno`` and the
  job driver :c:func:`omnifw_cal_job`: odometry, velocity, pose rate, the
  reference at *t*, the controller update: the control task's computation).
* **The ISA: RV32IMF, as a stand-in for the Nios II/f + FPH2.** No Nios II
  compiler can be installed here (none in Debian or PyPI; LLVM has no Nios II
  back end). RV32IMF is the nearest ISA with a packaged cross compiler and an
  emulator: a 32-bit load/store RISC with 32 registers, compare-and-branch on
  two registers, the same integer multiply/divide split, and a single-
  precision FPU with the FPH2's operations (add, sub, mul, div, sqrt,
  conversions, compares, min/max, neg/abs) and no double (double goes through
  libgcc's soft-float on both). It differs in a separate FP register file
  (FPH2 keeps floats in the general registers: ``fmv.x.w``/``fmv.w.x`` are
  priced as free moves, ``flw``/``fsw`` as ``ldw``/``stw``) and in how
  constants are built; the review in ``docs/firmware.md`` puts the proxy's
  error at about +-20 % against a real Nios II build.
* **The compiler**: Debian's ``riscv64-unknown-elf-gcc`` (its rv32imf/ilp32f
  multilib), the host build's flags (:data:`firmware.c.build.CFLAGS`: ``-O2
  -ffp-contract=off -fno-fast-math``, so no fused multiply-add, which FPH2
  does not have) without ``-fPIC -shared``.
* **The libm**: newlib 3.3.0's fdlibm code (Debian ``newlib-source``), the
  files the firmware calls compiled with the same flags (``-fno-builtin
  -D_IEEE_LIBM``: no errno wrappers). Newlib 3.3.0 selects this "obsolete"
  float code for nios2 too (``__OBSOLETE_MATH_DEFAULT``), so it is the code a
  Nios II BSP links. Double arithmetic is libgcc's soft-fp.
* **The emulator**: Unicorn (PyPI), RV32 mode. A block hook records the
  executed basic blocks; the trace is priced afterwards.

The timing model
----------------
Every figure is read from a :class:`firmware.cost.CpuCost` (default
:data:`firmware.cost.NIOS2F_FPH2_50MHZ`); nothing is typed here. Instructions
issue in order; each takes its table cycles (ALU 1, load/store 1, mul, div,
call 2, ret/jmp/callr 3, FPH2 add/sub 5, mul 4, div 16, sqrt 8, conversions
4/2, compare/neg 1). A late-result instruction (load, shift, mul, div) makes
a reader wait until :attr:`~firmware.cost.CpuCost.late_result_stall` cycles
after it ends, a multi-cycle FP instruction :attr:`~firmware.cost.CpuCost.
fp_dep_stall` cycles: only an instruction that reads the result waits, and
only for the cycles not already covered by the instructions in between.
Conditional branches go through a 2-bit counter per branch address (warm over
the replay): correctly predicted taken / not taken, or mispredicted. CSR
reads of the soft-float's rounding mode (which the Nios II soft-float does
not have) cost one ALU cycle. Caches and tightly-coupled memory hit (the
cost model's assumption); bus accesses are not in the job.

The inputs
----------
For each shipped scenario and law, a short co-simulation (model backend, C
firmware) records the QEP counts and the sample time of every control job;
the replay runs the emulated job on them from the controller's initial state,
so its state follows the co-simulation's. The emulated voltages are compared
with the host C library's on the same inputs (newlib's and glibc's libm
differ by an ulp here and there; the check allows 1e-3 V).
"""

from __future__ import annotations

import argparse
import bisect
import functools
import hashlib
import json
import math
import os
import shutil
import statistics
import struct
import subprocess
import sys
import tarfile
from dataclasses import dataclass
from pathlib import Path

from firmware.cost import CALIBRATION, NIOS2F_FPH2_50MHZ, CpuCost, hand_counts

from .build import CFLAGS, HEADERS, HERE, SOURCES, source_hash

__all__ = ["CalibrationUnavailable", "toolchain", "build_target", "Target", "Pricer",
           "Replay", "calibrate", "check", "CALIBRATION", "LIBM_POINTS"]

ROOT = HERE.parent.parent
#: the cross compiler's prefix (``$OMNIFW_CROSS`` overrides)
CROSS = os.environ.get("OMNIFW_CROSS", "riscv64-unknown-elf-")
ARCH = ("-march=rv32imf", "-mabi=ilp32f")
#: the host build's flags that make sense for a static bare-metal image
TARGET_CFLAGS = tuple(f for f in CFLAGS if f not in ("-fPIC", "-shared"))
#: newlib's source tarball (Debian ``newlib-source``; ``$OMNIFW_NEWLIB`` overrides)
NEWLIB_TARBALLS = ("/usr/src/newlib/newlib-3.3.0.tar.xz",)
#: the libm files the firmware's calls need (fdlibm float and double code)
NEWLIB_LIBM = (
    # float: sinf, cosf, atan2f, sqrtf, fmodf, tanhf and their kernels
    "math/sf_sin.c", "math/sf_cos.c", "math/kf_sin.c", "math/kf_cos.c", "math/ef_rem_pio2.c",
    "math/kf_rem_pio2.c", "math/sf_atan.c", "math/ef_atan2.c", "math/wf_atan2.c",
    "math/ef_sqrt.c", "math/wf_sqrt.c", "math/ef_fmod.c", "math/wf_fmod.c", "math/sf_fabs.c",
    "math/sf_floor.c", "common/sf_scalbn.c", "common/sf_copysign.c", "math/sf_tanh.c",
    "common/sf_expm1.c", "common/math_errf.c",
    # double: sin, cos, tanh, pow, atan2, sqrt (trajectory.c, odometry.c, the tanh of common.c)
    "math/s_sin.c", "math/s_cos.c", "math/k_sin.c", "math/k_cos.c", "math/e_rem_pio2.c",
    "math/k_rem_pio2.c", "math/s_tanh.c", "common/s_expm1.c", "math/s_fabs.c",
    "math/s_floor.c", "common/s_scalbn.c", "common/s_copysign.c", "math/e_pow.c",
    "math/w_pow.c", "math/e_sqrt.c", "math/w_sqrt.c", "math/e_atan2.c", "math/w_atan2.c",
    "math/s_atan.c", "common/s_nan.c", "common/math_err.c",
    # powf (a what-if build that calls it)
    "math/ef_pow.c", "math/wf_pow.c", "common/sf_nan.c",
)
NEWLIB_FLAGS = ("-std=gnu99", "-fno-builtin", "-D_IEEE_LIBM")
#: the calibration's own translation unit (not in the host library), and its flags
TARGET_SOURCE = "target.c"
RUNTIME_FLAGS = ("-ffreestanding", "-fno-tree-loop-distribute-patterns")

#: the builds measured, by name: the header -included in every firmware unit
#: (after the C library's headers) that makes it ("" for the C as shipped:
#: single precision throughout, the count deltas 32-bit ints, the phase wrap,
#: the firmware the co-simulation charges). A what-if build is one more entry.
VARIANTS = {"c": ""}

#: a what-if build's own flags (e.g. one that makes every double a float: its
#: constants single too, so 0.5 * x stays a float multiply)
VARIANT_FLAGS = ("-fsingle-precision-constant",)

#: libm functions priced alone at these arguments (rad; atan2: y, x)
LIBM_POINTS = {
    "sinf": (0.3, 0.7, 1.0, 1.5707964, 3.0, 7.3, 150.0, 201.0, 202.0, 300.0, 1000.0, 1e5),
    "cosf": (0.3, 0.7, 1.0, 1.5707964, 3.0, 7.3, 150.0, 201.0, 202.0, 300.0, 1000.0, 1e5),
    "atan2f": ((0.1, 1.0), (1.0, 0.1), (1.0, 1.0), (-0.5, -2.0), (2.0, -0.3), (1e-3, 5.0)),
    "tanhf": (0.01, 0.3, 1.0, 3.0, 12.0),
    "tanh": (0.01, 0.3, 1.0, 3.0, 12.0),
    "sin": (0.3, 1.0, 3.0, 7.3, 150.0, 1000.0, 1e6),
    "cos": (0.3, 1.0, 3.0, 7.3, 150.0, 1000.0, 1e6),
}
#: the parts of a job, by the firmware function that computes them
SEGMENTS = {"omnifw_odometry_update": "odometry", "omnifw_velocity_delta": "odometry",
            "omnifw_pose_rate": "odometry", "omnifw_traj_at": "reference",
            "omnifw_ctrl_update": "law"}
JOB = "omnifw_cal_job"
#: seconds of co-simulation recorded per scenario and law, by default
RECORD_SECONDS = 0.06
#: the check subset: scenario, jobs (``firmware/calibration.json`` "check")
CHECK_SCENARIO, CHECK_JOBS = "limacon", 8
#: largest |U| difference (V) between the emulated job and the host C build
U_TOLERANCE = 1e-3


class CalibrationUnavailable(RuntimeError):
    """A tool the calibration needs is missing; the message says what to install."""


# ------------------------------------------------------------------ the toolchain

def toolchain() -> dict:
    """The cross compiler, binutils and newlib tarball, or :class:`CalibrationUnavailable`."""
    tools = {}
    for t in ("gcc", "nm", "objdump"):
        p = shutil.which(CROSS + t)
        if p is None:
            raise CalibrationUnavailable(
                f"the calibration needs the RV32 cross compiler: {CROSS + t!r} is not on PATH "
                f"(Debian: `apt-get install gcc-riscv64-unknown-elf newlib-source`, or set "
                f"OMNIFW_CROSS to another riscv*-elf- prefix)")
        tools[t] = p
    env = os.environ.get("OMNIFW_NEWLIB")
    cands = (env,) if env else NEWLIB_TARBALLS
    tar = next((c for c in cands if c and Path(c).is_file()), None)
    if tar is None:
        raise CalibrationUnavailable(
            f"the calibration needs newlib's sources: none of {list(cands)} exists (Debian: "
            f"`apt-get install newlib-source`, or set OMNIFW_NEWLIB to a newlib-*.tar.xz)")
    tools["newlib"] = tar
    try:
        import unicorn  # noqa: F401
    except ImportError:
        raise CalibrationUnavailable("the calibration needs the unicorn emulator: "
                                     "`pip install 'omnisopc[calibrate]'` (unicorn from "
                                     "PyPI)") from None
    return tools


def _version(gcc: str) -> str:
    out = subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout
    return out.splitlines()[0].strip() if out else "unknown"


def _run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode:
        first = (p.stderr.strip().splitlines() or ["(no message)"])[0]
        raise RuntimeError(f"{Path(cmd[0]).name} failed (exit {p.returncode}): {first}")
    return p.stdout


def _newlib(tar: str, out: Path) -> Path:
    """The libm and libc/include trees of the newlib tarball, extracted under ``out``."""
    dest = out / "newlib"
    stamp = dest / ".extracted"
    if stamp.exists() and stamp.read_text() == tar:
        return dest
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    with tarfile.open(tar) as tf:
        top = tf.getmembers()[0].name.split("/")[0]
        want = (f"{top}/newlib/libm/", f"{top}/newlib/libc/include/")
        members = [m for m in tf.getmembers() if m.name.startswith(want)]
        tf.extractall(dest, members=members, filter="data")
    (dest / "src").symlink_to(Path(top) / "newlib")
    stamp.write_text(tar)
    return dest


def build_target(variant: str = "c", out: Path | None = None) -> Path:
    """Cross-compile the firmware (:data:`VARIANTS`), ``target.c`` and the
    newlib subset into a static RV32IMF image ``out/<variant>/omnifw-rv32.elf``
    (rebuilt when a source or flag changes); return its path."""
    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r}, expected one of {list(VARIANTS)}")
    tools = toolchain()
    out = (Path(out) if out is not None else ROOT / "build" / "calibration") / variant
    out.mkdir(parents=True, exist_ok=True)
    pre = ()
    if VARIANTS[variant]:
        hdr = out / "variant.h"
        hdr.write_text(VARIANTS[variant])
        pre = ("-include", str(hdr), *VARIANT_FLAGS)
    nl = _newlib(tools["newlib"], out.parent) / "src"
    inc = ("-isystem", str(nl / "libc" / "include"))
    h = hashlib.sha256()
    for name in SOURCES + HEADERS + (TARGET_SOURCE,):
        h.update((HERE / name).read_bytes())
    h.update(repr((TARGET_CFLAGS, ARCH, NEWLIB_FLAGS, NEWLIB_LIBM, RUNTIME_FLAGS, tools,
                   VARIANTS[variant], VARIANT_FLAGS if VARIANTS[variant] else ())).encode())
    elf = out / "omnifw-rv32.elf"
    stamp = out / "omnifw-rv32.hash"
    if elf.exists() and stamp.exists() and stamp.read_text() == h.hexdigest():
        return elf
    objs = []
    gcc = tools["gcc"]
    for f in NEWLIB_LIBM:
        o = out / ("lm_" + f.replace("/", "_").replace(".c", ".o"))
        _run([gcc, *ARCH, *TARGET_CFLAGS[1:], *NEWLIB_FLAGS, *inc,
              "-I", str(nl / "libm" / "common"), "-c", str(nl / "libm" / f), "-o", str(o)])
        objs.append(o)
    for f in SOURCES + (TARGET_SOURCE,):
        o = out / ("fw_" + f.replace(".c", ".o"))
        # (the runtime's memset is not to be compiled into a call of memset)
        own = RUNTIME_FLAGS if f == TARGET_SOURCE else ()
        _run([gcc, *ARCH, *TARGET_CFLAGS, *own, *pre, *inc, "-c", str(HERE / f), "-o", str(o)])
        objs.append(o)
    _run([gcc, *ARCH, "-nostdlib", f"-Wl,-e,omnifw_cal_return", "-Wl,--no-warn-rwx-segments",
          "-o", str(elf), *map(str, objs), "-lgcc"])
    stamp.write_text(h.hexdigest())
    return elf


# ------------------------------------------------------------------ decoding

# instruction classes -> (CpuCost field of the cycles, CpuCost field of the result
# latency a reader waits for, or None)
CLASSES = {
    "alu": ("alu", None), "shift": ("alu", "late_result_stall"),
    "load": ("load", "late_result_stall"), "store": ("store", None),
    "mul": ("imul", "late_result_stall"), "div": ("idiv", "late_result_stall"),
    "call": ("call_insn", None), "jump": ("call_insn", None), "ret": ("jmp_insn", None),
    "branch": (None, None), "csr": ("alu", None),
    "fadd": ("fadd", "fp_dep_stall"), "fsub": ("fsub", "fp_dep_stall"),
    "fmul": ("fmul", "fp_dep_stall"), "fdiv": ("fdiv", "fp_dep_stall"),
    "fsqrt": ("fsqrt", "fp_dep_stall"), "i2f": ("i2f", "fp_dep_stall"),
    "f2i": ("f2i", "fp_dep_stall"), "fcmp": ("fcmp", None), "fneg": ("fneg", None),
    "fmove": ("alu", None), "fmv": (None, None),
}
_F = 32             # f registers are 32..63 (FPH2: general registers too)


def decode(w: int):
    """``(class, rd, sources)`` of an RV32IMF instruction word; rd -1 for none.
    Raises ValueError for what the stand-in does not model (fused
    multiply-add, double-precision FP, compressed code)."""
    op, rd, f3 = w & 0x7F, (w >> 7) & 31, (w >> 12) & 7
    rs1, rs2, f7 = (w >> 15) & 31, (w >> 20) & 31, w >> 25
    xd = rd if rd else -1
    if w & 3 != 3:
        raise ValueError(f"compressed instruction {w:#06x}: build without the C extension")
    if op in (0x37, 0x17):                              # lui, auipc
        return "alu", xd, ()
    if op == 0x6F:                                      # jal
        return ("jump" if rd == 0 else "call"), xd, ()
    if op == 0x67:                                      # jalr: ret, jmp, callr
        return "ret", xd, (rs1,)
    if op == 0x63:
        return "branch", -1, (rs1, rs2)
    if op == 0x03:
        return "load", xd, (rs1,)
    if op == 0x23:
        return "store", -1, (rs1, rs2)
    if op == 0x13:
        return ("shift" if f3 in (1, 5) else "alu"), xd, (rs1,)
    if op == 0x33:
        if f7 == 1:
            return ("mul" if f3 < 4 else "div"), xd, (rs1, rs2)
        return ("shift" if f3 in (1, 5) else "alu"), xd, (rs1, rs2)
    if op == 0x07 and f3 == 2:                          # flw
        return "load", _F + rd, (rs1,)
    if op == 0x27 and f3 == 2:                          # fsw
        return "store", -1, (rs1, _F + rs2)
    if op == 0x53 and f7 & 3 == 0:                      # single-precision OP-FP
        fn = f7 >> 2
        fs = (_F + rs1, _F + rs2)
        if fn in (0, 1, 2, 3):
            return ("fadd", "fsub", "fmul", "fdiv")[fn], _F + rd, fs
        if fn == 0x0B:
            return "fsqrt", _F + rd, fs[:1]
        if fn == 0x04:                                  # fsgnj: mov, neg, abs, copysign
            return ("fmove" if rs1 == rs2 and f3 == 0 else "fneg"), _F + rd, fs
        if fn == 0x05:
            return "fcmp", _F + rd, fs                  # fmin, fmax
        if fn == 0x14:
            return "fcmp", xd, fs                       # feq, flt, fle
        if fn == 0x18:
            return "f2i", xd, fs[:1]                    # fcvt.w[u].s
        if fn == 0x1A:
            return "i2f", _F + rd, (rs1,)               # fcvt.s.w[u]
        if fn == 0x1C:
            return ("fmv" if f3 == 0 else "alu"), xd, fs[:1]    # fmv.x.w, fclass
        if fn == 0x1E:
            return "fmv", _F + rd, (rs1,)               # fmv.w.x
    if op == 0x73 and f3:                               # csrr*: the rounding mode, flags
        return "csr", xd, ((rs1,) if f3 < 4 else ())
    if op == 0x73:
        return "system", -1, ()
    if op == 0x0F:
        return "alu", -1, ()
    raise ValueError(f"instruction {w:#010x} (opcode {op:#04x}) is not modelled: expected "
                     f"RV32IMF without fused multiply-add (-ffp-contract=off) or double FP")


# ------------------------------------------------------------------ the image

@dataclass(frozen=True)
class Symbol:
    name: str
    addr: int
    size: int
    own: bool           # a firmware function (firmware/c), not libm / libgcc / target.c


class Target:
    """The cross-compiled image in a Unicorn RV32 machine: load, call functions,
    record the executed blocks."""

    STACK_TOP = 0x0080_0000
    STACK_SIZE = 0x0004_0000
    HEAP = 0x0100_0000
    HEAP_SIZE = 0x0001_0000

    def __init__(self, elf: Path, variant: str = "c"):
        from unicorn import UC_ARCH_RISCV, UC_HOOK_BLOCK, UC_MODE_RISCV32, Uc
        from unicorn import riscv_const as rc
        self.elf = Path(elf)
        self.variant = variant
        #: the struct format of the firmware's reals (the odometry, the reference
        #: and the job's state are floats; the creation parameters are doubles)
        self.real = "f"
        self.rc = rc
        data = self.elf.read_bytes()
        self.uc = uc = Uc(UC_ARCH_RISCV, UC_MODE_RISCV32)
        segs = self._segments(data)
        lo = min(a for a, _, _ in segs) & ~0xFFF
        hi = (max(a + m for a, _, m in segs) + 0xFFF) & ~0xFFF
        uc.mem_map(lo, hi - lo)
        for a, blob, _ in segs:
            uc.mem_write(a, blob)
        uc.mem_map(self.STACK_TOP - self.STACK_SIZE, self.STACK_SIZE)
        uc.mem_map(self.HEAP, self.HEAP_SIZE)
        self._heap = self.HEAP
        # mstatus.FS = initial: the F extension on
        uc.reg_write(rc.UC_RISCV_REG_MSTATUS, uc.reg_read(rc.UC_RISCV_REG_MSTATUS) | 1 << 13)
        self.gp = 0
        self.symbols = self._symbols()
        self.by_name = {s.name: s for s in self.symbols}
        self._starts = [s.addr for s in self.symbols]
        self._words = {}
        self.blocks = []
        uc.hook_add(UC_HOOK_BLOCK, self._on_block)

    @staticmethod
    def _segments(data: bytes):
        if data[:4] != b"\x7fELF" or data[4] != 1:
            raise ValueError("expected a 32-bit ELF image")
        phoff, = struct.unpack_from("<I", data, 28)
        phentsize, phnum = struct.unpack_from("<HH", data, 42)
        segs = []
        for i in range(phnum):
            typ, off, vaddr, _pa, filesz, memsz = struct.unpack_from(
                "<6I", data, phoff + i * phentsize)
            if typ == 1:
                segs.append((vaddr, data[off:off + filesz] + bytes(memsz - filesz), memsz))
        return segs

    def _symbols(self):
        nm = shutil.which(CROSS + "nm")
        own_objs = [self.elf.parent / ("fw_" + s.replace(".c", ".o")) for s in SOURCES]
        own = set()
        for o in own_objs:
            for line in _run([nm, "--defined-only", str(o)]).splitlines():
                parts = line.split()
                if len(parts) == 3 and parts[1] in "tT":
                    own.add(parts[2])
        syms = []
        for line in _run([nm, "-S", "--defined-only", str(self.elf)]).splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[2] in "tT":
                syms.append(Symbol(parts[3], int(parts[0], 16), int(parts[1], 16),
                                   parts[3] in own))
            elif len(parts) >= 3 and parts[-1] == "__global_pointer$":
                self.gp = int(parts[0], 16)
        syms.sort(key=lambda s: s.addr)
        return syms

    def symbol_at(self, addr: int) -> Symbol | None:
        i = bisect.bisect_right(self._starts, addr) - 1
        if i >= 0 and addr < self.symbols[i].addr + max(self.symbols[i].size, 4):
            return self.symbols[i]
        return None

    def word(self, addr: int) -> int:
        w = self._words.get(addr)
        if w is None:
            w = self._words[addr] = int.from_bytes(self.uc.mem_read(addr, 4), "little")
        return w

    def _on_block(self, uc, addr, size, _):
        self.blocks.append((addr, size))

    # -- memory helpers (a bump allocator in the heap region)
    def alloc(self, n: int, align: int = 8) -> int:
        a = (self._heap + align - 1) & ~(align - 1)
        if a + n > self.HEAP + self.HEAP_SIZE:
            raise MemoryError(f"calibration heap: {n} bytes do not fit")
        self._heap = a + n
        return a

    def put(self, fmt: str, *values) -> int:
        blob = struct.pack("<" + fmt, *values)
        a = self.alloc(max(len(blob), 1))
        self.uc.mem_write(a, blob)
        return a

    def cstr(self, s: str) -> int:
        return self.put(f"{len(s) + 1}s", s.encode())

    def write(self, addr: int, fmt: str, *values):
        self.uc.mem_write(addr, struct.pack("<" + fmt, *values))

    def read(self, addr: int, fmt: str):
        return struct.unpack("<" + fmt, self.uc.mem_read(addr, struct.calcsize("<" + fmt)))

    def call(self, name: str, *iargs: int, fargs: tuple = (), trace: bool = True):
        """Call function ``name`` with integer/pointer arguments in a0.. and
        float ones in fa0..; return ``(a0, fa0 bits, blocks executed)``."""
        rc, uc = self.rc, self.uc
        if len(iargs) > 8 or len(fargs) > 8:
            raise ValueError(f"call {name!r}: at most 8 register arguments of each kind")
        for i, v in enumerate(iargs):
            uc.reg_write(rc.UC_RISCV_REG_A0 + i, v & 0xFFFFFFFF)
        for i, v in enumerate(fargs):       # NaN-boxed single
            bits = struct.unpack("<I", struct.pack("<f", v))[0]
            uc.reg_write(rc.UC_RISCV_REG_F10 + i, 0xFFFFFFFF00000000 | bits)
        stop = self.by_name["omnifw_cal_return"].addr
        uc.reg_write(rc.UC_RISCV_REG_RA, stop)
        uc.reg_write(rc.UC_RISCV_REG_SP, self.STACK_TOP - 16)
        uc.reg_write(rc.UC_RISCV_REG_GP, self.gp)
        self.blocks = []
        uc.emu_start(self.by_name[name].addr, stop)
        blocks = [b for b in self.blocks if b[0] != stop] if trace else []
        self.blocks = []
        return (uc.reg_read(rc.UC_RISCV_REG_A0), uc.reg_read(rc.UC_RISCV_REG_A1),
                uc.reg_read(rc.UC_RISCV_REG_F10) & 0xFFFFFFFF, blocks)


# ------------------------------------------------------------------ pricing

class Pricer:
    """The Nios II/f + FPH2 timing model over executed blocks (module docs).

    :meth:`price` returns, for one call's trace, the cycles and how they split:
    by instruction class, stalls, branch outcomes, by *segment* (the firmware
    function the job driver called, :data:`SEGMENTS`) and by library function
    (a libm or libgcc function entered from firmware code, with its callees).
    """

    def __init__(self, target: Target, cost: CpuCost = NIOS2F_FPH2_50MHZ):
        self.t = target
        self.cost = cost
        self._dec = {}
        self.bht = {}

    def _info(self, addr: int):
        d = self._dec.get(addr)
        if d is None:
            cls, rd, srcs = decode(self.t.word(addr))
            base, late = CLASSES.get(cls, (None, None))
            cyc = getattr(self.cost, base) if base else 0
            lat = getattr(self.cost, late) if late else 0
            sym = self.t.symbol_at(addr)
            d = self._dec[addr] = (cls, rd, srcs, cyc, lat, sym)
        return d

    def price(self, blocks) -> dict:
        c = self.cost
        insns = [a for addr, size in blocks for a in range(addr, addr + size, 4)]
        ready = [0] * 64
        kind = [""] * 64
        t = 0
        counts, cyc_by = {}, {}
        stall = {"late": 0, "fp": 0}
        br = {"taken": 0, "not_taken": 0, "mispredict": 0}
        seg_cyc, lib_cyc, lib_calls = {}, {}, {}
        seg, lib = "job", None
        n = len(insns)
        for i in range(n):
            addr = insns[i]
            cls, rd, srcs, cyc, lat, sym = self._info(addr)
            name = sym.name if sym else "?"
            # which part of the job, which library call
            if name == JOB:
                seg = "job"
            elif seg == "job":                          # entering a part of the job
                seg = SEGMENTS.get(name, "job")
            if sym is not None and sym.own or name == JOB:
                lib = None
            elif lib is None:
                lib = name
                lib_calls[name] = lib_calls.get(name, 0) + 1
            start = t
            why = ""
            for s in srcs:
                if ready[s] > start:
                    start, why = ready[s], kind[s]
            if why:
                stall[why] += start - t
            if cls == "branch":
                nxt = insns[i + 1] if i + 1 < n else addr + 4
                taken = nxt != addr + 4
                ctr = self.bht.get(addr, 1)
                if (ctr >= 2) != taken:
                    cyc = c.branch_mispredict
                    br["mispredict"] += 1
                elif taken:
                    cyc = c.branch_taken
                    br["taken"] += 1
                else:
                    cyc = c.branch_not_taken
                    br["not_taken"] += 1
                self.bht[addr] = min(3, ctr + 1) if taken else max(0, ctr - 1)
            end = start + cyc
            if rd >= 0:
                if cls == "fmv":                        # a free move: the value's own time
                    ready[rd], kind[rd] = ready[srcs[0]], kind[srcs[0]]
                else:
                    ready[rd] = end + lat
                    kind[rd] = ("fp" if cls[0] == "f" or cls in ("i2f",) else "late") \
                        if lat else ""
            counts[cls] = counts.get(cls, 0) + 1
            cyc_by[cls] = cyc_by.get(cls, 0) + cyc
            spent = end - t
            seg_cyc[seg] = seg_cyc.get(seg, 0) + spent
            if lib is not None:
                lib_cyc[lib] = lib_cyc.get(lib, 0) + spent
            t = end
        return {"cycles": t, "instructions": n, "counts": counts, "class_cycles": cyc_by,
                "stalls": stall, "branches": br, "segments": seg_cyc, "libm": lib_cyc,
                "libm_calls": lib_calls}


# ------------------------------------------------------------------ the replay

def _scenario(name):
    from cosim.scenario import load_scenario
    return load_scenario(name)


def record(scenario: str, law: str, seconds: float = RECORD_SECONDS) -> dict:
    """The inputs of every control job of a short co-simulation (model backend,
    C firmware, the cost model's hand counts charged): the QEP counts, the sample cycle, and the first job's pose and
    wheel speeds (the replay starts from them)."""
    from cosim.run import run_case_cosim
    sc = _scenario(scenario)
    with hand_counts():         # not the table this run replaces
        tel, _ = run_case_cosim(sc, sc.cases[0], law, seconds, firmware="c")
    counts = [[int(v) for v in row] for row in tel["counts"]]
    return {"scenario": scenario, "law": law, "seconds": seconds,
            "clock_hz": sc.hardware.clock_hz,
            "counts": counts, "snap_cycle": [int(v) for v in tel["snap_cycle"]],
            "pose0": [float(v) for v in tel["odo_pose"][0]],
            "V0": [float(v) for v in tel["wheel_speed_est"][0]]}


class Replay:
    """One law of one scenario in the emulator: the controller and trajectory
    built in the image from the Python controller's parameters
    (:func:`firmware.c.param_values`: nothing typed twice), then one
    :meth:`job` per recorded control period."""

    def __init__(self, target: Target, pricer: Pricer, inputs: dict):
        from cosim.run import case_config, firmware_controller
        from firmware.c import param_values
        self.t, self.p = target, pricer
        sc = _scenario(inputs["scenario"])
        case = sc.cases[0]
        law = inputs["law"]
        hw = sc.hardware
        # the host C build (the check), as the co-simulation builds it
        self.host = firmware_controller("c", law, case.reference, 1.0 / hw.control_hz,
                                        hw.u_max, sc.controller_params(law))
        vals = param_values(law, self.host.python)
        tg = target
        d = tg.real
        ctrl, *_ = tg.call("omnifw_ctrl_new", tg.cstr(law), tg.put(f"{len(vals)}d", *vals),
                           len(vals), tg.cstr("target"), trace=False)
        if not ctrl:
            raise RuntimeError(f"the emulated omnifw_ctrl_new refused {law!r}")
        names, ps, ns = [], [], []
        ref = case.reference
        for piece in (ref.curve, ref.phi, ref.theta):
            pv = param_values(type(piece).__name__, piece)
            names.append(tg.cstr(type(piece).__name__))
            ps.append(tg.put(f"{max(1, len(pv))}d", *(pv or [0.0])))
            ns.append(len(pv))
        traj, *_ = tg.call("omnifw_cal_traj", tg.put("3I", *names), tg.put("3I", *ps),
                           tg.put("3i", *ns), tg.cstr("target"), trace=False)
        if not traj:
            raise RuntimeError(f"the emulated omnifw_cal_traj refused {ref!r}")
        from firmware.app import dead_reckoning
        odo, vel, rate = dead_reckoning(case_config(sc, case), code="c")
        from firmware import kinematics
        ov = param_values("odometry", odo)
        self.nodo = len(ov)
        cfg = ov + [vel._k, vel.a, 1.0 if vel.tau else 0.0, sc.plant.L, kinematics.S3,
                    kinematics.TWO_THIRDS, 0.0]
        self.cfg = tg.put(f"{len(cfg)}{d}", *cfg)
        self.t_addr = self.cfg + struct.calcsize(d) * (len(cfg) - 1)
        self.state = tg.put(f"6{d}", *inputs["pose0"], *inputs["V0"])
        self.counts = tg.put("3I", *(c & 0xFFFF_FFFF for c in inputs["counts"][0]))
        self.now = tg.alloc(12)
        self.out = tg.alloc(4 * 28)
        self.ctrl, self.traj = ctrl, traj
        self.clock = inputs["clock_hz"]
        self.inputs = inputs
        # the host C on the same inputs: its odometry and controller
        self.h_odo, self.h_vel, self.h_rate = odo, vel, rate
        odo.reset(tuple(inputs["pose0"]), tuple(inputs["counts"][0]))
        vel.V = list(inputs["V0"])
        self.L = sc.plant.L

    def job(self, k: int) -> dict:
        """Run and price job ``k`` (>= 1) of the recording; also run the host C
        build on the same counts and compare the voltages."""
        from firmware.control.common import Measurement
        tg = self.t
        now = self.inputs["counts"][k]
        t = self.inputs["snap_cycle"][k] / self.clock
        tg.write(self.now, "3I", *(c & 0xFFFF_FFFF for c in now))
        tg.write(self.t_addr, tg.real, t)
        *_, blocks = tg.call(JOB, self.ctrl, self.traj, self.cfg, self.nodo, self.state,
                             self.counts, self.now, self.out)
        res = self.p.price(blocks)
        U = tg.read(self.out, "3f")
        pose = self.h_odo.update(tuple(now))
        V = self.h_vel.update(self.h_odo.last_delta)
        rate = self.h_rate(pose[2], V, self.L)
        hu = self.host.update(Measurement(pose, rate, V), t).U
        diff = max(abs(a - b) for a, b in zip(U, hu))
        if not diff <= U_TOLERANCE:
            raise RuntimeError(f"job {k} of {self.inputs['scenario']}/{self.inputs['law']}: "
                               f"the emulated U {U} differs from the host C build's {tuple(hu)} "
                               f"by {diff:.3g} V, expected at most {U_TOLERANCE}")
        res["U"] = U
        res["U_diff"] = diff
        return res


def libm_costs(target: Target, pricer: Pricer, points: dict | None = None) -> dict:
    """Each libm function of ``points`` (default :data:`LIBM_POINTS`) priced
    alone (call and return included) at each argument, after a warm-up call
    (a warm predictor)."""
    out = {}
    for name, points in (points or LIBM_POINTS).items():
        rows = []
        for x in points:
            if name == "atan2f":
                args = dict(fargs=x)
            elif name in ("sin", "cos", "tanh"):        # ilp32f: a double in a0:a1
                lo, hi = struct.unpack("<II", struct.pack("<d", x))
                args = dict(iargs=(lo, hi))
            else:
                args = dict(fargs=(x,))
            for _ in range(2):
                *_, blocks = target.call(name, *args.get("iargs", ()),
                                         fargs=args.get("fargs", ()))
                res = pricer.price(blocks)
            rows.append({"x": list(x) if isinstance(x, tuple) else x,
                         "cycles": res["cycles"] + pricer.cost.call_insn,   # its ret is in
                         "instructions": res["instructions"]})
        out[name] = rows
    return out


def _summary(values):
    return {"min": min(values), "median": statistics.median_low(values), "max": max(values)}


def _law_summary(jobs: list) -> dict:
    """min/median/max of a law's jobs, whole and by segment, the median job's
    breakdown by class and library function."""
    cyc = [j["cycles"] for j in jobs]
    med = statistics.median_low(cyc)
    mj = next(j for j in jobs if j["cycles"] == med)
    segs = sorted({s for j in jobs for s in j["segments"]})
    return {
        "jobs": len(jobs),
        "cycles": _summary(cyc),
        "segments": {s: _summary([j["segments"].get(s, 0) for j in jobs]) for s in segs},
        "instructions": _summary([j["instructions"] for j in jobs]),
        "median_job": {"instructions": mj["instructions"], "counts": mj["counts"],
                       "class_cycles": mj["class_cycles"], "stalls": mj["stalls"],
                       "branches": mj["branches"], "libm_cycles": mj["libm"],
                       "libm_calls": mj["libm_calls"]},
    }


def calibrate(scenarios=None, laws=None, seconds: float = RECORD_SECONDS,
              cost: CpuCost = NIOS2F_FPH2_50MHZ, progress=print) -> dict:
    """Record, replay and price every (scenario, law) in every build of
    :data:`VARIANTS`; return the table that :data:`CALIBRATION` holds."""
    from cosim.scenario import CONTROLLER_NAMES
    scenarios = scenarios or _shipped_scenarios()
    laws = laws or list(CONTROLLER_NAMES)
    tools = toolchain()
    targets = {v: Target(build_target(v), v) for v in VARIANTS}
    builds = {v: {} for v in VARIANTS}
    check_in, check_cyc = {}, {v: {} for v in VARIANTS}
    for law in laws:
        jobs = {v: [] for v in VARIANTS}
        per_sc = {v: {} for v in VARIANTS}
        for sc in scenarios:
            inputs = record(sc, law, seconds)
            if sc == CHECK_SCENARIO:
                check_in[law] = _check_inputs(inputs)
            for v, tg in targets.items():
                rp = Replay(tg, Pricer(tg, cost), inputs)      # a cold predictor
                js = [rp.job(k) for k in range(1, len(inputs["counts"]))]
                if sc == CHECK_SCENARIO:
                    check_cyc[v][law] = [j["cycles"] for j in js[:CHECK_JOBS]]
                jobs[v] += js
                per_sc[v][sc] = _summary([j["cycles"] for j in js])
                if progress:
                    progress(f"{v:8s} {law:10s} {sc:10s} {len(js)} jobs, cycles "
                             f"{per_sc[v][sc]}")
        for v in VARIANTS:
            builds[v][law] = dict(_law_summary(jobs[v]), scenarios=per_sc[v],
                                  U_diff_max=max(j["U_diff"] for j in jobs[v]))
    return {
        "generated_by": "make calibrate (python -m firmware.c.calibrate)",
        "source_hash": source_hash(),
        "commit": _commit(),
        "compiler": _version(tools["gcc"]),
        "target_flags": list(ARCH + TARGET_CFLAGS),
        "libm": Path(tools["newlib"]).name + " (fdlibm code, " + " ".join(NEWLIB_FLAGS) + ")",
        "isa": "RV32IMF as a stand-in for Nios II/f + FPH2 (firmware/c/calibrate.py)",
        "cost_table": "firmware.cost.NIOS2F_FPH2_50MHZ" if cost == NIOS2F_FPH2_50MHZ
        else repr(cost),
        "record": {"seconds": seconds, "scenarios": list(scenarios), "backend": "model",
                   "firmware": "c"},
        "host_check_U_tolerance_V": U_TOLERANCE,
        "variants": {v: {"define": VARIANTS[v], "laws": builds[v]} for v in VARIANTS},
        "libm": libm_costs(targets["c"], Pricer(targets["c"], cost)),
        "check": {"scenario": CHECK_SCENARIO, "jobs": CHECK_JOBS, "inputs": check_in,
                  "cycles": check_cyc},
    }


def _check_inputs(inputs: dict) -> dict:
    n = CHECK_JOBS + 1
    return dict(inputs, counts=inputs["counts"][:n], snap_cycle=inputs["snap_cycle"][:n])


def check(table: dict | None = None, variants=None) -> dict:
    """Re-derive the check subset of the stored table on a fresh machine and
    predictor; return ``{(variant, law): (stored, measured)}`` per-job cycles."""
    table = table or json.loads(CALIBRATION.read_text())
    out = {}
    for v in variants or table["check"]["cycles"]:
        elf = build_target(v)
        for law, inputs in table["check"]["inputs"].items():
            tg = Target(elf, v)
            rp = Replay(tg, Pricer(tg), inputs)
            got = [rp.job(k)["cycles"] for k in range(1, len(inputs["counts"]))]
            out[v, law] = (table["check"]["cycles"][v][law], got)
    return out


def _shipped_scenarios() -> list:
    return sorted(p.stem for p in (ROOT / "cosim" / "scenarios").glob("*.toml"))


def _commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True).stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware.c.calibrate", description=__doc__
                                 .split("\n\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="re-derive the stored table's check subset and compare")
    ap.add_argument("--seconds", type=float, default=RECORD_SECONDS,
                    help=f"co-simulated seconds recorded per scenario and law "
                         f"(default {RECORD_SECONDS})")
    ap.add_argument("--scenario", action="append", help="only these scenarios")
    ap.add_argument("--law", action="append", help="only these laws")
    ap.add_argument("--out", type=Path, default=CALIBRATION, help="the table to write")
    a = ap.parse_args(argv)
    try:
        if a.check:
            bad = 0
            for (v, law), (want, got) in check().items():
                ok = want == got
                bad += not ok
                print(f"{v:8s} {law:10s} {'ok' if ok else 'DIFFERS'}: stored {want}, "
                      f"measured {got}")
            return 1 if bad else 0
        table = calibrate(a.scenario, a.law, a.seconds)
    except CalibrationUnavailable as e:
        print(f"calibrate: {e}", file=sys.stderr)
        return 2
    a.out.write_text(json.dumps(table, indent=1, sort_keys=False) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
