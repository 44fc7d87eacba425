/* The hardware as the compiled firmware sees it: time, the IRQ line, the bus.
 *
 * One table of C functions, filled by whoever simulates the hardware (the
 * co-simulation engine, cosim/csrc/engine/bind_engine.cpp, hands out its own
 * with Engine.platform_table()), so that firmware/c/image.c runs on it
 * without a Python call per access. The functions are those of the Python
 * firmware's platform (firmware/rtos.py Platform, firmware/hal.py Bus):
 *
 *   now        the current cycle
 *   irq        the level of the IRQ line: 1 high, 0 low
 *   advance    run up to n >= 1 cycles, stopping once the IRQ line is high
 *              when stop_on_irq (else exactly n); the cycles advanced
 *   read32     one bus read; the Avalon response (0 OKAY, 2 SLVERR,
 *              3 DECODEERROR), the data in *data
 *   write32    one bus write of all bytes; the response
 *   state      the plant's state now into out (the runner's truth record)
 *
 * Any of them returns a negative value when the simulator failed (it keeps
 * the error to raise it once the firmware has returned). Included by C and
 * C++: plain types only. */
#ifndef OMNIFW_PLATFORM_H
#define OMNIFW_PLATFORM_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct omnifw_platform {
    void *ctx;
    long long (*now)(void *ctx);
    int (*irq)(void *ctx);
    long long (*advance)(void *ctx, long long n, int stop_on_irq);
    int (*read32)(void *ctx, unsigned address, unsigned *data);
    int (*write32)(void *ctx, unsigned address, unsigned data);
    int (*state)(void *ctx, double *out);
} omnifw_platform;

#ifdef __cplusplus
}
#endif
#endif
