/* The bare-metal runtime of the calibration build (firmware/c/calibrate.py):
 * what the C firmware needs of a C library besides libm, for a cross build
 * that runs in an instruction-set emulator with no operating system. It is
 * not part of the host library (build.py SOURCES).
 *
 * The allocator is a bump allocator over a static arena (the firmware
 * allocates its controller and trajectory once, at start-up, as a
 * MicroC/OS-II application would from a static pool); the string functions
 * serve the by-name look-ups at creation. None of this runs in a control job,
 * whose cycles are what the calibration measures. */
#include <stddef.h>
#include <string.h>

#include "internal.h"

static unsigned char arena[16384] __attribute__((aligned(16)));
static size_t arena_used;

void *malloc(size_t n)
{
    n = (n + 15u) & ~(size_t)15u;
    if (n > sizeof arena - arena_used)
        return 0;
    void *p = arena + arena_used;
    arena_used += n;
    return p;
}

void *calloc(size_t k, size_t n)
{
    unsigned char *p = malloc(k * n);
    if (p)
        for (size_t i = 0; i < k * n; i++)
            p[i] = 0;
    return p;
}

void free(void *p)
{
    (void)p;        /* start-up allocations live as long as the firmware */
}

void *memcpy(void *d, const void *s, size_t n)
{
    unsigned char *a = d;
    const unsigned char *b = s;
    while (n--)
        *a++ = *b++;
    return d;
}

void *memmove(void *d, const void *s, size_t n)
{
    unsigned char *a = d;
    const unsigned char *b = s;
    if (a < b)
        while (n--)
            *a++ = *b++;
    else
        while (n--)
            a[n] = b[n];
    return d;
}

void *memset(void *d, int c, size_t n)
{
    unsigned char *a = d;
    while (n--)
        *a++ = (unsigned char)c;
    return d;
}

size_t strlen(const char *s)
{
    size_t n = 0;
    while (s[n])
        n++;
    return n;
}

int strcmp(const char *a, const char *b)
{
    while (*a && *a == *b)
        a++, b++;
    return (unsigned char)*a - (unsigned char)*b;
}

char *strcpy(char *d, const char *s)
{
    char *r = d;
    while ((*d++ = *s++))
        ;
    return r;
}

char *strcat(char *d, const char *s)
{
    strcpy(d + strlen(d), s);
    return d;
}

/* newlib's errno (libm's overflow paths set it) */
int *__errno(void)
{
    static int value;
    return &value;
}

/* where the emulator stops: functions are called with ra pointing here */
void omnifw_cal_return(void)
{
    for (;;)
        __asm__ volatile("ebreak");
}

/* a trajectory from its three pieces (omnifw_traj_new with its ten
 * arguments as arrays: the calibration passes everything in the eight
 * argument registers) */
omnifw_traj *omnifw_cal_traj(const char *const names[3], const double *const p[3],
                             const int n[3], const char *libm)
{
    return omnifw_traj_new(names[0], p[0], n[0], names[1], p[1], n[1], names[2], p[2], n[2],
                           libm);
}

/* cfg: the odometry's parameters (omnifw_param_names("odometry")), then these */
enum { CAL_VEL_K, CAL_VEL_A, CAL_FILTERED, CAL_L, CAL_S3, CAL_K23, CAL_T, CAL_N };

/* one control job of the firmware's control task (firmware/app.py
 * _control_task) from the QEP counts to the wheel voltages: odometry,
 * velocity, pose rate, the reference at t, the controller update, with the
 * controller's libm table. state: pose[3], V[3]; counts: the previous
 * snapshot, replaced by now */
void omnifw_cal_job(omnifw_ctrl *c, const omnifw_traj *tr, const float *cfg, int nodo,
                    float *state, unsigned counts[3], const unsigned now[3], omnifw_out *out)
{
    const float *v = cfg + nodo;
    int d[3];
    omnifw_ref ref;
    omnifw_meas m;
    omnifw_odometry_update(c->m, cfg, state, counts, now, d);
    for (int i = 0; i < 3; i++)
        counts[i] = now[i];
    omnifw_velocity_delta(v[CAL_VEL_K], v[CAL_VEL_A], v[CAL_FILTERED] != 0.0f, d, state + 3);
    for (int i = 0; i < 3; i++) {
        m.pose[i] = state[i];
        m.wheel_speed[i] = state[3 + i];
    }
    omnifw_pose_rate(c->m, state[2], state + 3, v[CAL_L], v[CAL_S3], v[CAL_K23], m.pose_rate);
    omnifw_traj_at(tr, v[CAL_T], &ref);
    omnifw_ctrl_update(c, &ref, &m, out);
}
