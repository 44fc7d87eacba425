"""cosim.encoder on its C++ solver: the limits of 64-bit quarter states, the
errors Python's math.floor/ceil raised, jumps at tau = 0, and the cost per
crossing (printed, not asserted)."""

import math
import time

import numpy as np
import pytest

from cosim.encoder import EncoderBank, EncoderParams, EncoderStats

CLK = 50_000_000
K512 = 4 * 512 / (2 * math.pi)


def test_jump_of_a_million_quarters_is_one_event():
    # the crossings of a jump all land on c0 + 1: one merged event, no loop per quarter
    b = EncoderBank(1, EncoderParams(), CLK)
    b.reset([0.5 / K512], cycle=10)
    a = (1_000_000 + 0.5) / K512
    ev = b.edges(20, 30, [a], [0.0], [a], [0.0])
    assert ev == [(21, 0, 0, 0, 0, 1_000_000)]   # 10**6 = 0 mod 4: only the index falls
    assert b.counts() == [1_000_000]
    assert b.stats == [EncoderStats(crossings=1_000_000, events=1, merged=999_999,
                                    merged_events=1)]
    ev = b.edges(30, 40, [-a], [0.0], [-a], [0.0])
    assert ev == [(31, 0, 0, 1, 0, 2_000_001)] and b.counts() == [-1_000_001]


def test_nan_and_infinite_angles_raise_as_math_floor():
    b = EncoderBank(2, EncoderParams(), CLK)
    with pytest.raises(ValueError, match=r"^cannot convert float NaN to integer$"):
        b.reset([0.0, math.nan])
    with pytest.raises(OverflowError, match=r"^cannot convert float infinity to integer$"):
        b.reset([-math.inf, 0.0])
    b.reset([0.0, 0.0])
    z = [0.0, 0.0]
    with pytest.raises(ValueError, match=r"^cannot convert float NaN to integer$"):
        b.edges(0, 100, [math.nan, 0.0], z, z, z)
    with pytest.raises(OverflowError, match=r"^cannot convert float infinity to integer$"):
        b.edges(100, 200, z, z, [0.0, math.inf], z)


def test_quarter_state_beyond_2_pow_52_is_refused():
    b = EncoderBank(1, EncoderParams(lines=1), CLK)
    k = 4 / (2 * math.pi)
    b.reset([2.0**52 / k * 0.999])
    with pytest.raises(OverflowError, match=r"beyond \+-2\*\*52$"):
        b.reset([2.0**53 / k])
    b.reset([0.0])
    with pytest.raises(OverflowError, match=r"beyond \+-2\*\*52$"):
        b.edges(0, 10, [0.0], [0.0], [-2.0**53 / k], [0.0])


def test_channel_limit_and_cycle_types():
    with pytest.raises(ValueError, match=r"^EncoderBank n_channels = 33, expected at most 32 "
                                         r"\(the port vectors are 32-bit\)$"):
        EncoderBank(33)
    b = EncoderBank(32, EncoderParams(lines=1), 1000)
    w = 2 * math.pi * 100
    a = [0.1] * 32
    pe = b.pin_events(0, 100, a, [w] * 32, [0.1 + 2 * math.pi / 10] * 32, [w] * 32)
    assert pe and all(v in (0, 2**32 - 1) for _, _, v in pe)
    z = [0.0] * 32
    with pytest.raises(ValueError, match=r"^encoder step c0 = 1\.5, expected an integer cycle$"):
        b.edges(1.5, 200, z, z, z, z)
    with pytest.raises(ValueError, match=r"^encoder step c1 = True, expected an integer cycle$"):
        b.edges(100, True, z, z, z, z)
    # numpy integers are cycles too, checked as ints
    with pytest.raises(ValueError, match=r"^encoder step c1 = 150, expected > c0 = 150$"):
        b.edges(np.int64(150), np.int64(150), z, z, z, z)
    with pytest.raises(ValueError, match=r"^encoder step c0 = 50, expected >= the last step's "
                                         r"end 100$"):
        b.edges(np.int32(50), 150, z, z, z, z)
    assert b.edges(np.int64(100), np.uint16(150), np.zeros(32), tuple(z), z, iter(z)) == []
    with pytest.raises(ValueError, match=r"^encoder rate1 of length 31, expected 32$"):
        b.edges(150, 160, z, z, z, z[1:])


def _load(K, W=25_000):
    """Three channels at 280 k crossings/s each (512 lines), slowly modulated."""
    j = np.arange(K + 1)[:, None]
    c = np.arange(3)[None, :]
    t = j * W / CLK
    w = 280_000.0 / K512 * np.where(c == 1, -1.0, 1.0)
    amp = 0.2 * np.abs(w) / 7.0
    om = 7.0 + c
    ang = w * t + amp * np.sin(om * t + c) + 0.1 * c
    rate = w + amp * om * np.cos(om * t + c)
    return (j[:, 0] * W).astype(np.int64), ang, rate


def test_cost_per_crossing(capsys):
    """Not a timing assertion: CPU ns per crossing for 3 channels at 280 k
    crossings/s each in windows of 25 000 cycles at 50 MHz through
    :meth:`EncoderBank.pin_events` (the C++ solver plus the Python lists),
    min/median/max of 5 runs."""
    cycles, ang, rate = _load(2000)
    al, rl, cl = ang.tolist(), rate.tolist(), cycles.tolist()
    runs = []
    for _ in range(5):
        b = EncoderBank(3, EncoderParams(), CLK)
        b.reset(al[0])
        t0 = time.process_time()
        for j in range(len(cl) - 1):
            b.pin_events(cl[j], cl[j + 1], al[j], rl[j], al[j + 1], rl[j + 1])
        dt = time.process_time() - t0
        n = sum(s.crossings for s in b.stats)
        runs.append(dt / n * 1e9)
    runs.sort()
    assert n / 3 / (len(cl) - 1) == pytest.approx(140, rel=0.05)
    with capsys.disabled():
        print(f"\nencoder pin_events (3 x 280 k crossings/s, 25 000-cycle windows): "
              f"{runs[0]:.0f}/{runs[2]:.0f}/{runs[4]:.0f} ns per crossing (min/median/max of 5)")


def test_a_step_solved_in_pieces_is_the_whole_step():
    # The engine solves a window's crossings only as far as the hardware needs
    # their pins (EncoderBank::begin/extend): the writes, counts and statistics
    # of a step extended piece by piece to its end are those of pin_events,
    # for fast and slow, monotone and turning wheels, with and without index.
    rng = np.random.default_rng(15)
    params = [EncoderParams(), EncoderParams(index=False), EncoderParams(lines=100, invert=True)]
    whole = EncoderBank(3, params, CLK)
    pieces = EncoderBank(3, params, CLK)
    c0, n_writes = 0, 0
    angles = rng.uniform(-3.0, 3.0, 3)
    rates = rng.normal(0.0, 40.0, 3)
    for bank in (whole, pieces):
        bank.reset(angles, cycle=0)
    for _ in range(300):
        N = int(rng.integers(2, 30_000))
        c1 = c0 + N
        rates1 = rates + rng.normal(0.0, 60.0, 3) * (rng.random() < 0.5)
        angles1 = angles + (rates + rates1) / 2 * N / CLK + rng.normal(0.0, 0.02, 3)
        ends = sorted(set(int(e) for e in rng.integers(c0 - 5, c1 + 5, rng.integers(0, 6))))
        want = whole.pin_events(c0, c1, angles, rates, angles1, rates1)
        got = pieces._native.pin_events_pieces(c0, c1, angles, rates, angles1, rates1, ends)
        assert got == want, (c0, c1, ends)
        assert pieces.counts() == whole.counts() and pieces.stats == whole.stats
        n_writes += len(want)
        c0, angles, rates = c1, angles1, rates1
    assert n_writes > 10_000


def test_an_abandoned_step_restarts_clean():
    # a window cut early (reset before the step is solved) leaves nothing behind
    b, ref = EncoderBank(1, EncoderParams(), CLK), EncoderBank(1, EncoderParams(), CLK)
    b.reset([0.0], cycle=0)
    b._native.pin_events_pieces(0, 10_000, [0.0], [300.0], [0.06], [300.0], [500])
    for bank in (b, ref):
        bank.reset([0.01], cycle=500)
    args = (600, 20_000, [0.01], [-200.0], [-0.05], [-200.0])
    assert b.pin_events(*args) == ref.pin_events(*args)
    assert b.stats == ref.stats and b.counts() == ref.counts()
