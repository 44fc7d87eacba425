"""Board tops: the SoPC with the UART bridge as its host, on real FPGA boards.

Each board module describes where the encoder inputs, the DAC bus and
strobes and the UART sit on the board's connectors (as amaranth-boards
resources), and which clock the SoPC runs at. :class:`BoardTop` is the same
for every board: :class:`hdl.uart_bridge.BridgedSoPC` wired to those pins,
the SoPC's ``irq`` on an LED.

=============  ============================  =========  =====  =================================
board          FPGA                          clock      QEP    UART
=============  ============================  =========  =====  =================================
icebreaker     iCE40UP5K-SG48 (Lattice)      24.75 MHz  1 ch   the on-board FT2232H, channel B
icebreaker3    iCE40UP5K-SG48 (Lattice)      22.9 MHz   3 ch   as icebreaker; hdl.qep_tdm's QEP
hx8k           iCE40HX8K-CT256 (Lattice)     50.25 MHz  3 ch   the on-board FT2232H, channel B
ulx3s          LFE5U-25F-BG381 (ECP5)        50 MHz     3 ch   the on-board FT231X
de0nano        EP4CE22F17C6 (Cyclone IV E)   50 MHz     3 ch   GPIO-0 header → 3.3 V USB-serial
de10_lite      10M50DAF484C7G (MAX 10)       50 MHz     3 ch   Arduino header D0/D1 → USB-serial
=============  ============================  =========  =====  =================================

The UP5K is too small for three channels of :mod:`hdl.qep` (``make synth``):
the ``icebreaker`` build carries one, for bring-up and the open flow's timing
report. ``icebreaker3`` carries three on the time-multiplexed QEP
(:mod:`hdl.qep_tdm`), the robot's iCEBreaker build (co-simulated with
``omnisopc run ... --qep tdm --clock-hz 22875000``).

``docs/fpga.md`` has the pin tables; :func:`pinout` gives them as data.
"""

from .top import Board, BoardTop, BOARDS, get_board, pinout

__all__ = ["Board", "BoardTop", "BOARDS", "get_board", "pinout"]
