"""CPU-cost model of the firmware: a 50 MHz Nios II/f with a floating-point unit.

Firmware blocks do not run in simulated time by themselves; each block says
what it would have executed (so many float adds, so many ``sinf`` calls, so
many function calls...) through a :class:`CostMeter`, and the task then
charges the total with ``yield os.compute(meter.take())``. The RTOS also
charges its own services (context switch, ISR entry/exit, tick, posts) from
the same table.

Bus accesses are **not** in this table: a load or store that leaves the CPU
over Avalon-MM takes what the co-simulated bus takes, and the HAL advances
the platform by that amount itself.

Ref: Nios II (Classic) Processor Reference Guide, Intel doc 683620 / 683836,
     §5.2.8 "Instruction Performance" (Table "Instruction Execution
     Performance for Nios II/f Core") and §5.2.2.1 "Multiply and Divide
     Performance" (Table "Hardware Multiply and Divide Details for the
     Nios II/f Core").
Ref: Nios II Custom Instruction User Guide, Intel doc 683242, §6.4 "Floating
     Point Hardware 2 Operations" (FPH2 cycle table; same table in 683620
     §2.3.3.1 "Floating Point Custom Instruction 2 Component").

Each field of :class:`CpuCost` is tagged in its comment as **[datasheet]**
(a figure read from one of the references above) or **[estimate]** (our own
estimate, with the reasoning given). ``docs/rtos.md`` repeats the table.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import operator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CpuCost", "NIOS2F_FPH2_50MHZ", "CostMeter", "CALIBRATION", "measured_job_cycles",
           "hand_counts", "INSTRUCTION_FIELDS"]

#: the measured cycles of the compiled control job (``make calibrate``,
#: ``firmware/c/calibrate.py``; docs/firmware.md)
CALIBRATION = Path(__file__).resolve().parent / "calibration.json"


@dataclass(frozen=True)
class CpuCost:
    """Cycle costs of one Nios II/f configuration (all values in CPU cycles).

    The defaults describe a Nios II/f at 50 MHz on a Stratix-class device
    (DSP-block 32x32 multiplier, hardware divider), instruction and data
    caches hitting (tightly-coupled or cached on-chip RAM), and the
    Floating Point Hardware 2 (FPH2) custom instructions for single
    precision. Double precision has no hardware and goes through the
    libgcc soft-float routines.

    Change any figure with :func:`dataclasses.replace` (or :meth:`with_`);
    the instance is frozen so a run's model cannot drift.
    """

    clock_hz: int = 50_000_000

    # ---- integer pipeline [datasheet: 683620 §5.2.8 / §5.2.2.1] ----------
    alu: int = 1                # add, sub, logic, compare, move
    load: int = 1               # cache/TCM hit; +2 late-result stall if used next
    store: int = 1              # cache/TCM hit
    late_result_stall: int = 2  # load/mul/shift result used by the next instruction
    branch_taken: int = 2       # correctly predicted, taken
    branch_not_taken: int = 1   # correctly predicted, not taken
    branch_mispredict: int = 4  # pipeline flush
    imul: int = 1               # DSP-block 32x32 multiplier (+2 latency)
    idiv: int = 35              # SRT radix-2 divider (683836); 683620 gives 4-66
    wrctl: int = 4              # wrctl status (interrupt enable/disable): pipeline flush
    call_insn: int = 2          # call, jmpi (and br, an unconditional branch: taken)
    jmp_insn: int = 3           # jmp, ret, callr

    # ---- function call overhead [estimate] -----------------------------
    # call + ret (5, datasheet) + prologue/epilogue of a small non-leaf
    # function compiled with -O2: ~4 callee-saved stores + 4 reloads +
    # sp/fp adjust + argument moves. ~18 cycles, cache hits assumed.
    call: int = 18

    # ---- single-precision FPU: FPH2 custom instructions [datasheet: 683242 §6.4]
    fadd: int = 5
    fsub: int = 5
    fmul: int = 4
    fdiv: int = 16
    fsqrt: int = 8
    fcmp: int = 1               # fcmplts .. fcmpnes, fmins/fmaxs (combinational)
    fneg: int = 1               # fnegs, fabss (combinational)
    i2f: int = 4                # floatis
    f2i: int = 2                # fixsi / round
    # The FPH2 cycle column excludes up to 2 stall cycles on the Nios II/f when
    # the next instruction uses a multi-cycle result [datasheet note, 683242].
    # Control-law code is mostly dependent chains, so charge the worst case.
    fp_dep_stall: int = 2

    # ---- double precision, libgcc soft-float on Nios II [estimate] -------
    # No double hardware in FPH2: __adddf3/__muldf3/__divdf3 are integer
    # routines of ~40-200 instructions with branches. Order-of-magnitude
    # figures from instruction counts of the generic soft-fp code; measure
    # on hardware before trusting them.
    dadd: int = 90
    dmul: int = 110
    ddiv: int = 320
    dsqrt: int = 900
    dcmp: int = 30

    # ---- newlib libm, single precision with FPH2 (-mcustom-*) --------------
    # sinf/cosf/atan2f [measured: make calibrate, newlib 3.3.0's fdlibm for the
    # RV32 stand-in, call and return included]: sinf 113-335 and cosf 154-337
    # up to 201 rad (the firmware wraps its arguments to [-pi, pi)), atan2f
    # 183-326 (median 264). The hand counts' sinf/cosf 300 stands; atan2f was
    # 450. tanf/expf/logf [estimate]: like sinf, ~300-420.
    sinf: int = 300
    cosf: int = 300
    tanf: int = 420
    atan2f: int = 264
    expf: int = 320
    logf: int = 320

    # ---- newlib libm, double precision on soft-float [estimate] ----------
    # 30-60 double operations at ~100 cycles each plus reduction: thousands.
    sin: int = 4500
    cos: int = 4500
    tan: int = 6000
    atan2: int = 7000
    exp: int = 5000
    log: int = 5000

    # ---- MicroC/OS-II services on Nios II/f [port] ------------------------
    # From the uC/OS-II Nios II port (Ports/NiosII/GNU/os_cpu_a.S, os_cpu.h)
    # and the HAL's alt_exception_entry.S / alt_irq_handler.c, instruction by
    # instruction at the figures above, and uC/OS-II V2.93 compiled for the
    # RV32 stand-in and timed with the same prices (docs/firmware.md, "RTOS
    # figures from the uC/OS-II Nios II port"; ../shared/reference/nios2-costs.md
    # section 1e). They were 300 / 250 / 150 / 120 / 6, estimates, before.
    os_ctx_sw: int = 100           # OS_Sched ~40-60 + OSCtxSw ~40 (task level)
    os_int_ctx_sw: int = 100       # OSIntCtxSw (OSCtxSw's code) ~40 + the pend's tail ~60
    os_int_enter: int = 70         # exception entry, 21-register save, dispatch, OSIntEnter
    os_int_exit: int = 90          # OSIntExit ~50-68 + HAL restore and eret ~28
    os_time_tick: int = 80         # OSTimeTick fixed part
    os_time_tick_per_task: int = 15  # OSTimeTick walk over each TCB
    os_call: int = 100             # generic OS service (pend/post/accept/dly/create)
    os_flag_per_waiter: int = 40   # OSFlagPost per waiting node examined
    os_critical: int = 8           # OS_ENTER_CRITICAL: rdctl 1 + its late result 2 + andi 1 + wrctl 4

    # ---- the PC link: lwIP (raw TCP over netconn) on Nios II/f [estimate] --
    # No published per-packet cycle figure of lwIP on a Nios II was found
    # (Intel's AN-440 "Accelerating Nios II Networking Applications" names
    # copying and checksumming as the dominant costs but gives throughput
    # only, for the NicheStack). The rows are instruction-path estimates of
    # lwIP 2.x on a cached /f, to be replaced by a measurement:
    # * per received frame: the MAC driver's low_level_input and pbuf_alloc
    #   (~150), ethernet_input (~80), ip4_input with its 20-byte header
    #   checksum (~200), tcp_input: PCB demultiplexing, sequence checks,
    #   tcp_receive and the delayed-ACK bookkeeping (~900), the ACK segment
    #   it sends (tcp_output of an empty segment, ~600), the netconn mailbox
    #   post and the application's recv (~300 with two OS calls): ~2,200;
    lwip_rx_frame: int = 2200
    # * per sent frame: netconn_write and tcp_write (~400), tcp_output with
    #   the segment and its TCP header (~700), ip4_output (~250),
    #   ethernet_output / etharp_output (~200), low_level_output (~150),
    #   the mailbox and semaphore of the netconn call (~300): ~2,000;
    lwip_tx_frame: int = 2000
    # * per payload byte, both ways: the TCP checksum over the payload (the
    #   32-bit-at-a-time inet_chksum, ~1.25 cycles per 4 bytes plus the load's
    #   late result) and one copy between the application buffer and the pbuf
    #   (a load and a store per word): ~1 cycle per byte each; 2.
    lwip_per_byte: int = 2
    # The frame protocol (firmware/link/protocol.py) in C: table-driven
    # CRC-32 (zlib's crc32: a load from the table, xor, shift, a loop branch
    # per byte, ~6 instructions with a late result): 8 cycles per byte.
    crc32_per_byte: int = 8
    # Encoding or decoding and range-checking one field of a message (a
    # load/store of the value, byte swaps, two compares for its range): 20.
    proto_per_field: int = 20
    # The hello's token is checked against its SHA-256 (the firmware keeps
    # the digest): one compression of a 64-byte block is 64 rounds of ~40
    # ALU instructions plus the 48-word message schedule (~700): ~3,500.
    sha256_block: int = 3500

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise TypeError(f"CpuCost.{f.name} must be an int, not {v!r}")
            if v < 0:
                raise ValueError(f"CpuCost.{f.name} must be >= 0, not {v!r}")
        if self.clock_hz <= 0:
            raise ValueError(f"CpuCost.clock_hz must be > 0, not {self.clock_hz!r}")

    @property
    def call_ret(self) -> int:
        """A call and its return, the instructions alone (call 2 + ret 3)."""
        return self.call_insn + self.jmp_insn

    def with_(self, **changes: int) -> "CpuCost":
        """A copy with some figures changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def us(self, cycles: int) -> float:
        """Cycles to microseconds at :attr:`clock_hz`."""
        return cycles * 1e6 / self.clock_hz


#: Default model: Nios II/f, 50 MHz, FPH2, caches hitting.
NIOS2F_FPH2_50MHZ = CpuCost()


def _count(name: str, value: object) -> int:
    # the counts the firmware passes are plain non-negative ints: one test for them
    if value.__class__ is int and value >= 0:
        return value  # type: ignore[return-value]
    try:
        n = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise TypeError(f"{name} must be an integer count, not {value!r}") from None
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an integer count, not {value!r}")
    if n < 0:
        raise ValueError(f"{name} must be >= 0, not {n!r}")
    return n


class CostMeter:
    """Accumulates the cycle cost of a block of firmware.

    >>> m = CostMeter()
    >>> m.fops(add=12, mul=20, div=2).trig(sin=4, cos=4, atan2=1).call(3)  # doctest: +ELLIPSIS
    <CostMeter pending=... total=...>
    >>> cycles = m.take()    # then: yield os.compute(cycles)

    Every method returns the meter, so calls chain. :meth:`take` returns the
    cycles accumulated since the last take and resets the pending count;
    :attr:`total` keeps the running sum over the meter's life.

    A block whose op counts are constant can be priced once and charged with
    :meth:`cycles` (the same total, to the cycle)::

        JOB = CostMeter(model).fops(mul=9, add=6).call(1).take()
        ...
        meter.cycles(JOB)
    """

    __slots__ = ("model", "_pending", "_taken", "_fop", "_fcomb")

    def __init__(self, model: CpuCost = NIOS2F_FPH2_50MHZ) -> None:
        if not isinstance(model, CpuCost):
            raise TypeError(f"model must be a CpuCost, not {model!r}")
        self.model = model
        self._pending = 0
        self._taken = 0             # cycles returned by take() so far
        s = model.fp_dep_stall
        # cycles of each multi-cycle FP op, dependency stall included (fops order)
        self._fop = (model.fadd + s, model.fsub + s, model.fmul + s, model.fdiv + s,
                     model.fsqrt + s, model.i2f + s, model.f2i + s)
        self._fcomb = (model.fcmp, model.fneg)

    def __repr__(self) -> str:
        return f"<CostMeter pending={self._pending} total={self.total}>"

    @property
    def pending(self) -> int:
        """Cycles accumulated since the last :meth:`take`."""
        return self._pending

    @property
    def total(self) -> int:
        """Cycles accumulated over the meter's life."""
        return self._taken + self._pending

    def cycles(self, n: int) -> "CostMeter":
        """Charge a raw number of cycles."""
        if n.__class__ is not int or n < 0:
            n = _count("cycles", n)
        self._pending += n
        return self

    def fops(self, *, add: int = 0, sub: int = 0, mul: int = 0, div: int = 0,
             sqrt: int = 0, cmp: int = 0, neg: int = 0, i2f: int = 0,
             f2i: int = 0) -> "CostMeter":
        """Single-precision operations on the FPH2 custom instructions.

        Multi-cycle operations (add, sub, mul, div, sqrt, i2f, f2i) also pay
        :attr:`CpuCost.fp_dep_stall` each; combinational ones (cmp, neg/abs,
        min/max) do not.
        """
        a, b, m, d, q, i, f = self._fop
        c, n = self._fcomb
        total = (_count("add", add) * a + _count("sub", sub) * b + _count("mul", mul) * m
                 + _count("div", div) * d + _count("sqrt", sqrt) * q
                 + _count("i2f", i2f) * i + _count("f2i", f2i) * f
                 + _count("cmp", cmp) * c + _count("neg", neg) * n)
        self._pending += total
        return self

    def dops(self, *, add: int = 0, sub: int = 0, mul: int = 0, div: int = 0,
             sqrt: int = 0, cmp: int = 0) -> "CostMeter":
        """Double-precision operations (libgcc soft-float; estimates)."""
        c = self.model
        self._pending += ((_count("add", add) + _count("sub", sub)) * c.dadd
                          + _count("mul", mul) * c.dmul + _count("div", div) * c.ddiv
                          + _count("sqrt", sqrt) * c.dsqrt + _count("cmp", cmp) * c.dcmp)
        return self

    def trig(self, *, sin: int = 0, cos: int = 0, tan: int = 0, atan2: int = 0,
             exp: int = 0, log: int = 0, double: bool = False) -> "CostMeter":
        """newlib libm calls: ``sinf``... by default, ``sin``... if ``double``."""
        c = self.model
        if double:
            lat = (c.sin, c.cos, c.tan, c.atan2, c.exp, c.log)
        else:
            lat = (c.sinf, c.cosf, c.tanf, c.atan2f, c.expf, c.logf)
        self._pending += (_count("sin", sin) * lat[0] + _count("cos", cos) * lat[1]
                          + _count("tan", tan) * lat[2] + _count("atan2", atan2) * lat[3]
                          + _count("exp", exp) * lat[4] + _count("log", log) * lat[5])
        return self

    def iops(self, *, alu: int = 0, mul: int = 0, div: int = 0) -> "CostMeter":
        """Integer ALU, multiply and divide instructions."""
        c = self.model
        self._pending += (_count("alu", alu) * c.alu + _count("mul", mul) * c.imul
                          + _count("div", div) * c.idiv)
        return self

    def mem(self, *, load: int = 0, store: int = 0, stalls: int = 0) -> "CostMeter":
        """Loads/stores that hit the cache or TCM (not bus accesses to IP).

        ``stalls`` counts loads whose result is used by the next instruction
        (each pays :attr:`CpuCost.late_result_stall`).
        """
        c = self.model
        self._pending += (_count("load", load) * c.load + _count("store", store) * c.store
                          + _count("stalls", stalls) * c.late_result_stall)
        return self

    def branch(self, *, taken: int = 0, not_taken: int = 0,
               mispredict: int = 0) -> "CostMeter":
        """Conditional branches by outcome."""
        c = self.model
        self._pending += (_count("taken", taken) * c.branch_taken
                          + _count("not_taken", not_taken) * c.branch_not_taken
                          + _count("mispredict", mispredict) * c.branch_mispredict)
        return self

    def call(self, n: int = 1) -> "CostMeter":
        """``n`` function calls (call/ret plus prologue/epilogue)."""
        self._pending += _count("n", n) * self.model.call
        return self

    def take(self) -> int:
        """Return the pending cycles and reset them to zero."""
        n = self._pending
        self._pending = 0
        self._taken += n
        return n


#: False while :func:`hand_counts` is active
_use_calibration = [True]


@contextlib.contextmanager
def hand_counts():
    """Within it, :func:`measured_job_cycles` is ``None`` for every law: the
    firmware charges the hand counts (the calibration records its inputs so,
    so that the table it writes does not depend on the table it replaces)."""
    _use_calibration.append(False)
    try:
        yield
    finally:
        _use_calibration.pop()


@functools.cache
def _calibrated_laws() -> dict:
    try:
        table = json.loads(CALIBRATION.read_text())
    except FileNotFoundError:
        return {}
    return {law: v["cycles"]["max"] for law, v in table["variants"]["c"]["laws"].items()}


#: the figures the calibration prices instructions with (firmware/c/calibrate.py
#: Pricer): a cost table that changes one of them invalidates the measured jobs
INSTRUCTION_FIELDS = ("alu", "load", "store", "late_result_stall", "branch_taken",
                      "branch_not_taken", "branch_mispredict", "imul", "idiv", "call_insn",
                      "jmp_insn", "fadd", "fsub", "fmul", "fdiv", "fsqrt", "fcmp", "fneg",
                      "i2f", "f2i", "fp_dep_stall")


def measured_job_cycles(law: str | None, model: CpuCost = NIOS2F_FPH2_50MHZ) -> int | None:
    """The cycles of one control job of ``law`` (odometry, velocity estimate,
    pose rate, reference, the law: from the QEP counts to the voltages) in
    the C firmware as shipped, cross-compiled and priced on
    :data:`NIOS2F_FPH2_50MHZ` instruction by instruction (``make
    calibrate``): the **worst** job measured on the shipped scenarios.

    A job's cycles depend on its arguments (libm paths, the laws' branches:
    the improved law's jobs span 4,501-7,968 cycles over the shipped
    scenarios, the others' within 15 %) and the firmware charges one figure
    per law; the worst one, because the deadline and the improved law's
    sampled-loop bound must hold for every job (what a WCET figure gives).
    ``None`` for a law the table does not have, or for a ``model`` whose
    :data:`INSTRUCTION_FIELDS` are not the calibration's (then the hand counts
    are charged).
    """
    if not _use_calibration[-1] or any(getattr(model, f) != getattr(NIOS2F_FPH2_50MHZ, f)
                                       for f in INSTRUCTION_FIELDS):
        return None
    return _calibrated_laws().get(law)
