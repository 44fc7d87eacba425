"""The link core under cocotb, through the whole generated sopc.v, on Verilator
and (where installed) Icarus."""

import pytest

from cocotb_util import run_cocotb, simulators, generated_verilog


@pytest.fixture(scope="module")
def sopc_v():
    return [generated_verilog()["sopc"]]


@pytest.mark.parametrize("sim", simulators())
def test_link_cocotb(sim, sopc_v):
    run_cocotb(sim=sim, toplevel="sopc", sources=sopc_v, module="cocotb_link",
               name="sopc-link")
