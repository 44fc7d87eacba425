/* The firmware image: the whole of the co-simulated firmware in C, run on an
 * omnifw_platform (platform.h) with no Python between two control periods.
 *
 * It is the compiled form of firmware/app.py's App on firmware/rtos.py's
 * Kernel, for the plain configuration (no supervision, no PC link, the
 * "delta" velocity, the law and the reference in C): the ISR, the control,
 * supervisor and telemetry tasks, their drivers' bus accesses and the
 * kernel's scheduling, every cycle charged from the same cost figures. The
 * Python stays the golden model: firmware/c/image.py starts the App in
 * Python (its start-up code, OSStart), hands the running to the image and
 * writes the image's state back into the App and the Kernel, so that their
 * telemetry(), report() and statistics are the Python's own code; the
 * reference runs tie the two transfer for transfer (tests/test_image.py).
 *
 * No constant is typed here: every cycle figure, address, field position,
 * priority and parameter comes in at creation, by name
 * (omnifw_image_int_names, omnifw_image_real_names: firmware/c/image.py
 * fills them from the App, its drivers and the Kernel). */
#ifndef OMNIFW_IMAGE_H
#define OMNIFW_IMAGE_H

#include "omnifw.h"
#include "platform.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct omnifw_image omnifw_image;

/* the names of the integer and of the real parameters, ';'-separated, in the
 * order omnifw_image_new takes them */
const char *omnifw_image_int_names(void);
const char *omnifw_image_real_names(void);
/* the names of what omnifw_image_counters gives, ';'-separated */
const char *omnifw_image_counter_names(void);
/* doubles per telemetry record (firmware/app.py TELEMETRY_FIELDS, in order) */
int omnifw_image_record_len(void);
/* the names of a task switch's reasons (TraceEntry.reason), ';'-separated */
const char *omnifw_image_reason_names(void);

/* The image, in the state of a Kernel just started (OSStart) with the App's
 * three tasks created and not yet run, or 0 (a count is wrong, out of range,
 * or memory). snap: 3 addresses per QEP channel (pos, delta, capture, as
 * QEP.snapshot reads them); flags, perr: each channel's flags and phase-error
 * count registers; dac: the 3 channel registers, then ctrl. odo: the
 * odometry's parameters (omnifw_param_names("odometry")). The controller and
 * the trajectory stay the caller's. */
omnifw_image *omnifw_image_new(const omnifw_platform *pf, const long long *ints, int ni,
                               const double *reals, int nr, const unsigned *snap,
                               const unsigned *flags, const unsigned *perr,
                               const unsigned *dac, const float *odo, int nodo,
                               const omnifw_libm *odo_libm, const omnifw_libm *rate_libm,
                               omnifw_ctrl *ctrl, const omnifw_traj *traj);
void omnifw_image_free(omnifw_image *im);

/* The runner's loop: for k in k0..k1-1, run until cycle start + (k+1) period,
 * then note now() in cycles[k - k0] and the plant's state in
 * xs[(k - k0) * nstate ...]. Returns 0, or an OMNIFW_IMAGE_* error (the
 * periods done in *done either way; omnifw_image_error says what). */
int omnifw_image_run(omnifw_image *im, long long start, long long period, long long k0,
                     long long k1, long long *cycles, double *xs, int nstate, long long *done);

enum {
    OMNIFW_IMAGE_OK = 0,
    OMNIFW_IMAGE_PLATFORM = 1,  /* a platform call failed: the simulator holds the error */
    OMNIFW_IMAGE_BUS = 2,       /* a transfer answered an error: op, address, response */
    OMNIFW_IMAGE_BAD = 3        /* the platform or a value broke a rule: the message */
};
/* the last error: its message, and for OMNIFW_IMAGE_BUS out = {write, address,
 * response} */
const char *omnifw_image_error(const omnifw_image *im, long long out[3]);

/* the counters (omnifw_image_counter_names) and the CPU usage of the last
 * statistics window (NaN before the first) */
void omnifw_image_counters(const omnifw_image *im, long long *out, double *cpu_window);
/* per task (control, supervisor, telemetry, idle): state (0 ready, 1 pend),
 * runs, cycles, dly */
void omnifw_image_tasks(const omnifw_image *im, long long out[4][4]);

/* Logs kept as rings of the Python's deque lengths. Each call copies the
 * entries numbered from..total-1 (the oldest still held if from is older)
 * into out, at most max; returns how many, and the number of the first in
 * *first (max 0: copies nothing, returns how many there are). Telemetry records: omnifw_image_record_len doubles each; the task
 * switch trace: (cycle, previous task or -1, next task, reason) each;
 * control_cycles: one each; overruns: (cycle, job); QEP events: (cycle,
 * channel, flags); phase errors the ISR saw: (cycle, channel). */
enum {
    OMNIFW_LOG_RECORDS = 0, OMNIFW_LOG_TRACE = 1, OMNIFW_LOG_CONTROL = 2,
    OMNIFW_LOG_OVERRUN = 3, OMNIFW_LOG_QEP = 4, OMNIFW_LOG_PERR = 5
};
long long omnifw_image_log(const omnifw_image *im, int log, long long from, void *out,
                           long long max, long long *first);
/* the newest control record (in flight or not); 0 if none yet */
int omnifw_image_last_record(const omnifw_image *im, double *out);
/* the odometry's pose (x, y, theta) and the velocity estimate, now */
void omnifw_image_dead_reckoning(const omnifw_image *im, double out[6]);
/* per flag bit and channel the supervisor's counts (out[bit * channels + ch]),
 * then per channel the phase-error counts */
void omnifw_image_qep_counts(const omnifw_image *im, long long *flag_counts,
                             long long *phase_errors);

#ifdef __cplusplus
}
#endif
#endif
