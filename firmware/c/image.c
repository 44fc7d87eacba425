/* The firmware image (image.h): firmware/app.py's App on firmware/rtos.py's
 * Kernel, compiled. Each function below names the Python it is the
 * translation of; the order of every charge, bus access and state change is
 * the Python's, so that the transfers, the IRQ cycles and the telemetry are
 * the same bit for bit (tests/test_image.py). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image.h"

#define MAXCH 8                     /* QEP channels the image takes */
#define NFLAGS 16                   /* QEP flag bits it counts */
#define REC 36                      /* doubles per telemetry record */

/* -- parameters, by name (image.py fills them) ----------------------------------------- */

#define INT_PARAMS(X) \
    X(os_call) X(ctx_sw) X(int_ctx_sw) X(int_enter) X(int_exit) X(tick_cost) \
    X(flag_per_waiter) X(stat_ticks) X(sem_max) \
    X(prio_control) X(prio_supervisor) X(prio_telemetry) X(prio_idle) \
    X(isr_cycles) X(intc_call) X(timer_call) X(qep_call) X(wd_call) X(snap_cycles) \
    X(law_cycles) X(volts_cycles) X(values_cycles) X(record_cycles) X(sup_cycles) \
    X(telemetry_cycles) \
    X(irq_timer) X(irq_qep) X(irq_wd) X(intc_pending) X(intc_enable) X(intc_enable_mask) \
    X(timer_status) \
    X(qep_channels) X(qep_latch) X(qep_latch_word) X(qep_irq_pending) X(qep_irq_shift) \
    X(qep_irq_mask) X(qep_all_flags) X(qep_perr_bit) X(qep_wd_bit) \
    X(pos_shift) X(pos_mask) X(pos_sign) \
    X(wd_key) X(wd_kick_word) X(wd_status) X(wd_fault_shift) X(wd_timeout_shift) \
    X(dac_lo) X(dac_hi) X(dac_req_mask) X(dac_req_shift) X(dac_update_word) X(dac_sim) \
    X(kick_ticks) X(queue_size) X(time_origin) X(clock_hz) \
    X(ev_qep) X(ev_watchdog) X(ev_overrun) X(ev_mask) X(err_timeout) X(err_q_full) \
    X(count0) X(count1) X(count2) X(vel_filtered) X(os_cycles0) X(isr_cycles0) X(mark0) \
    X(win_start0) X(trace_len) X(control_len) X(overrun_len) X(qep_len) X(perr_len) \
    X(records_len)

#define REAL_PARAMS(X) \
    X(dac_lsb) X(gain) X(L) X(S3) X(two_thirds) X(vel_k) X(vel_a) X(x0) X(y0) X(theta0) \
    X(v0) X(v1) X(v2)

#define COUNTERS(X) \
    X(os_time) X(ctx_sw_ctr) X(int_ctr) X(isr_cycles) X(os_cycles) X(mark) X(owner) \
    X(cur) X(why) X(from_isr) X(win_start) X(win_idle) X(jobs) X(overruns) \
    X(telemetry_dropped) X(kicks) X(kicked_at_job) X(busy) X(release_cycle) \
    X(watchdog_irq) X(watchdog_fault_cycle) X(watchdog_fault_timeout) X(qep_watchdog_cycle) \
    X(qep_watchdog_ch) X(perr_mask) X(sem_count) X(flags) X(queue_len) X(odo_updates) \
    X(delta0) X(delta1) X(delta2) X(count0) X(count1) X(count2) X(reads) X(writes) \
    X(qep_taken)

#define NAME(n) #n ";"
#define ENUM(n) P_##n,
#define CENUM(n) C_##n,
enum { INT_PARAMS(ENUM) N_INTS };
enum { REAL_PARAMS(ENUM) N_REALS };
enum { COUNTERS(CENUM) N_COUNTERS };

const char *omnifw_image_int_names(void) { static const char s[] = INT_PARAMS(NAME); return s; }
const char *omnifw_image_real_names(void) { static const char s[] = REAL_PARAMS(NAME); return s; }
const char *omnifw_image_counter_names(void) { static const char s[] = COUNTERS(NAME); return s; }
int omnifw_image_record_len(void) { return REC; }

/* the kernel's names of a task switch's reason (TraceEntry.reason) */
enum { WHY_SCHED, WHY_START, WHY_ISR, WHY_POST, WHY_SEMPEND, WHY_QPEND, WHY_FLAGPEND };
const char *omnifw_image_reason_names(void) {
    return "sched;start;isr;post;OSSemPend;OSQPend;OSFlagPend;";
}

/* -- the kernel's objects ------------------------------------------------------------- */

enum { T_CONTROL, T_SUPERVISOR, T_TELEMETRY, T_IDLE, NTASK };
enum { ST_READY = 0, ST_PEND = 1 };
enum { OWN_OS = -1, OWN_ISR = -2 };
enum { E_SEM, E_FLAGS, E_QUEUE, NEVENT };
enum { R_COMPUTE, R_PEND };

typedef struct {                    /* what a pend returns (its _try or _fail) */
    long long err, flags;           /* the flag group's flags_ready */
    int msg;                        /* the queue's message: a slot of the pool, or -1 */
} result;

typedef struct {
    int prio, state, pc;            /* pc: where the task resumes */
    long long compute_left, dly, runs, cycles;
    int pend_on;                    /* an event, or -1 */
    int has_send;
    result send;
} tcb;

typedef struct {                    /* a ring of fixed-size entries */
    unsigned char *buf;
    long long cap, total;
    int size;
} ring;

struct omnifw_image {
    omnifw_platform pf;
    long long p[N_INTS];
    double r[N_REALS];
    unsigned snap[3 * MAXCH], qflags[MAXCH], qperr[MAXCH], dac[4];
    float odo[16];
    const omnifw_libm *odo_m, *rate_m;
    omnifw_ctrl *ctrl;
    const omnifw_traj *traj;
    int nch;

    /* kernel */
    tcb t[NTASK];
    int cur, hi, owner, why, from_isr, int_nesting;
    long long os_time, ctx_sw_ctr, int_ctr, isr_cycles, os_cycles, mark, win_start, win_idle;
    double cpu_window;
    long long sem_count, flags;
    int waiters[NEVENT][NTASK], nwait[NEVENT];
    int *q;                         /* the queue's messages: pool slots, FIFO */
    long long q_head, q_len;
    /* records in flight, a ring of queue_size + 2 slots taken in order: at most
     * queue_size queued and one handed to the telemetry task, plus the new one */
    double *pool;
    int pool_next, pool_len;

    /* app */
    long long isr_m, ctl_m, sup_m;  /* the three CostMeters: cycles not yet taken */
    long long jobs, overruns, dropped, kicks, kicked_at_job, release_cycle;
    int busy;
    long long watchdog_irq, wd_fault_cycle, wd_fault_timeout, qep_wd_cycle, qep_wd_ch;
    long long perr_mask, enable_mask;
    long long flag_counts[NFLAGS * MAXCH], phase_errors[MAXCH];
    int delta[3];
    long long odo_updates;
    float pose[3], V[3];
    double bld[REC], rec[REC];      /* the record being built; the last one */
    int have_last;
    long long pose_counts[3];       /* Odometry.counts: the QEP positions of the last update */
    /* between the control task's resume points */
    long long snap_cycle, release;
    omnifw_out out;
    double tsec;

    ring records, trace, control, overrun, qep, perr;
    long long reads, writes;        /* HAL.reads, HAL.writes */
    long long qep_taken;            /* QEP events the supervisor has popped */

    int error;
    long long err_info[3];
    char msg[256];
};

/* -- rings ---------------------------------------------------------------------------- */

static int ring_init(ring *g, long long cap, int size) {
    g->cap = cap;
    g->size = size;
    g->total = 0;
    g->buf = calloc((size_t)cap, (size_t)size);
    return g->buf != 0;
}

static void *ring_push(ring *g) {
    void *e = g->buf + (size_t)(g->total % g->cap) * (size_t)g->size;
    g->total++;
    return e;
}

long long omnifw_image_log(const omnifw_image *im, int log, long long from, void *out,
                           long long max, long long *first) {
    const ring *g = log == OMNIFW_LOG_RECORDS ? &im->records : log == OMNIFW_LOG_TRACE ?
        &im->trace : log == OMNIFW_LOG_CONTROL ? &im->control : log == OMNIFW_LOG_OVERRUN ?
        &im->overrun : log == OMNIFW_LOG_QEP ? &im->qep : log == OMNIFW_LOG_PERR ? &im->perr : 0;
    if (!g) return -1;
    long long lo = g->total - g->cap;
    if (from < lo) from = lo;
    if (from < 0) from = 0;
    long long n = g->total - from;
    *first = from;
    if (max <= 0) return n;             /* how many there are */
    if (n > max) n = max;
    for (long long i = 0; i < n; i++)
        memcpy((unsigned char *)out + (size_t)i * (size_t)g->size,
               g->buf + (size_t)((from + i) % g->cap) * (size_t)g->size, (size_t)g->size);
    return n;
}

/* -- errors --------------------------------------------------------------------------- */

static int fail(omnifw_image *im, int code, const char *msg) {
    if (!im->error) {
        im->error = code;
        snprintf(im->msg, sizeof im->msg, "%s", msg);
    }
    return code;
}

const char *omnifw_image_error(const omnifw_image *im, long long out[3]) {
    memcpy(out, im->err_info, sizeof im->err_info);
    return im->msg;
}

/* -- the platform (Kernel._adv, _charge; HAL.read_at, write_at) ---------------------- */

#define TRY(x) do { int e_ = (x); if (e_) return e_; } while (0)

static int now(omnifw_image *im, long long *c) {
    *c = im->pf.now(im->pf.ctx);
    return *c < 0 ? fail(im, OMNIFW_IMAGE_PLATFORM, "platform now() failed") : 0;
}

/* Kernel._adv: 1..n cycles, stopping early when the IRQ line is high */
static int adv(omnifw_image *im, long long n, long long *got) {
    long long g = im->pf.advance(im->pf.ctx, n, 1);
    if (g < 0) return fail(im, OMNIFW_IMAGE_PLATFORM, "platform advance() failed");
    if (g < 1 || g > n) {
        char m[128];
        snprintf(m, sizeof m, "platform.advance(%lld) returned %lld; expected 1..%lld", n, g, n);
        return fail(im, OMNIFW_IMAGE_BAD, m);
    }
    *got = g;
    return 0;
}

/* Kernel._charge: n cycles with interrupts masked */
static int charge(omnifw_image *im, long long n) {
    if (n <= 0) return 0;
    long long g = im->pf.advance(im->pf.ctx, n, 0);
    if (g < 0) return fail(im, OMNIFW_IMAGE_PLATFORM, "platform advance_masked() failed");
    if (g != n) {
        char m[128];
        snprintf(m, sizeof m, "platform.advance_masked(%lld) returned %lld; expected %lld", n, g,
                 n);
        return fail(im, OMNIFW_IMAGE_BAD, m);
    }
    return 0;
}

static int bus_error(omnifw_image *im, int write, unsigned a, int resp) {
    im->err_info[0] = write;
    im->err_info[1] = a;
    im->err_info[2] = resp;
    return fail(im, OMNIFW_IMAGE_BUS, write ? "bus write error" : "bus read error");
}

static int rd(omnifw_image *im, unsigned a, unsigned *d) {
    int resp = im->pf.read32(im->pf.ctx, a, d);
    if (resp < 0) return fail(im, OMNIFW_IMAGE_PLATFORM, "platform read32() failed");
    im->reads++;
    return resp ? bus_error(im, 0, a, resp) : 0;
}

static int wr(omnifw_image *im, unsigned a, unsigned d) {
    int resp = im->pf.write32(im->pf.ctx, a, d);
    if (resp < 0) return fail(im, OMNIFW_IMAGE_PLATFORM, "platform write32() failed");
    im->writes++;
    return resp ? bus_error(im, 1, a, resp) : 0;
}

/* -- the kernel (firmware/rtos.py Kernel) --------------------------------------------- */

/* Kernel._flush */
static void flush(omnifw_image *im, long long now_) {
    long long d = now_ - im->mark;
    if (d) {
        if (im->owner >= 0) im->t[im->owner].cycles += d;
        else if (im->owner == OWN_ISR) im->isr_cycles += d;
        else im->os_cycles += d;
    }
    im->mark = now_;
}

/* Kernel._set_owner */
static void set_owner(omnifw_image *im, int owner, long long now_) {
    if (owner == im->owner) return;
    flush(im, now_);
    im->owner = owner;
}

/* the highest ready task (Kernel._hi: the ready list's lowest set bit) */
static void rescan(omnifw_image *im) {
    int best = T_IDLE;
    for (int i = 0; i < NTASK; i++)
        if (im->t[i].state == ST_READY && im->t[i].prio < im->t[best].prio) best = i;
    im->hi = best;
}

/* Kernel._make_ready */
static void make_ready(omnifw_image *im, int i, result send) {
    im->t[i].state = ST_READY;
    im->t[i].send = send;
    im->t[i].has_send = 1;
    if (im->t[i].prio < im->t[im->hi].prio) im->hi = i;
}

/* Kernel._block */
static void block(omnifw_image *im, int i) {
    im->t[i].state = ST_PEND;
    if (i == im->hi) rescan(im);
}

/* Kernel._unlist */
static void unlist(omnifw_image *im, int i) {
    int e = im->t[i].pend_on, n = im->nwait[e], k = 0;
    for (int j = 0; j < n; j++)
        if (im->waiters[e][j] != i) im->waiters[e][k++] = im->waiters[e][j];
    im->nwait[e] = k;
    im->t[i].pend_on = -1;
}

/* Kernel._wake */
static void wake(omnifw_image *im, int i, result res) {
    unlist(im, i);
    im->t[i].dly = 0;
    make_ready(im, i, res);
    if (!im->int_nesting) im->why = WHY_POST;
}

/* _Event._highest_waiter */
static int highest_waiter(const omnifw_image *im, int e) {
    int best = -1;
    for (int j = 0; j < im->nwait[e]; j++) {
        int i = im->waiters[e][j];
        if (best < 0 || im->t[i].prio < im->t[best].prio) best = i;
    }
    return best;
}

static result res_of(long long err, long long flags, int msg) {
    result r = {err, flags, msg};
    return r;
}

/* what a pend returns on err (_Event._fail: the semaphore's err, the flag
 * group's (0, err), the queue's (None, err): the same result here) */
static result fail_result(long long err) {
    return res_of(err, 0, -1);
}

/* _try of the app's pends: the semaphore, the flag group (SET_ANY, consume), the queue */
static int try_event(omnifw_image *im, int e, result *res) {
    if (e == E_SEM) {
        if (im->sem_count > 0) {
            im->sem_count--;
            *res = res_of(0, 0, -1);
            return 1;
        }
        return 0;
    }
    if (e == E_FLAGS) {
        long long rdy = im->flags & im->p[P_ev_mask];
        if (rdy != 0) {
            im->flags &= ~rdy & 0xFFFFFFFFLL;
            *res = res_of(0, rdy, -1);
            return 1;
        }
        return 0;
    }
    if (im->q_len) {
        int m = im->q[im->q_head];
        im->q_head = (im->q_head + 1) % im->p[P_queue_size];
        im->q_len--;
        *res = res_of(0, 0, m);
        return 1;
    }
    return 0;
}

/* Semaphore.post */
static int sem_post(omnifw_image *im) {
    TRY(charge(im, im->p[P_os_call]));
    int w = highest_waiter(im, E_SEM);
    if (w >= 0) {
        wake(im, w, res_of(0, 0, -1));
        return 0;
    }
    if (im->sem_count < im->p[P_sem_max]) im->sem_count++;
    return 0;
}

/* FlagGroup.post(flags, OS_FLAG_SET): waiters in priority order */
static int flag_post(omnifw_image *im, long long flags) {
    TRY(charge(im, im->p[P_os_call] + im->p[P_flag_per_waiter] * im->nwait[E_FLAGS]));
    im->flags |= flags;
    int order[NTASK], n = im->nwait[E_FLAGS];
    memcpy(order, im->waiters[E_FLAGS], sizeof(int) * (size_t)n);
    for (int a = 1; a < n; a++)         /* sorted(waiters, key=prio): stable */
        for (int b = a; b > 0 && im->t[order[b]].prio < im->t[order[b - 1]].prio; b--) {
            int x = order[b];
            order[b] = order[b - 1];
            order[b - 1] = x;
        }
    for (int j = 0; j < n; j++) {
        result r;
        if (try_event(im, E_FLAGS, &r)) wake(im, order[j], r);
    }
    return 0;
}

/* Queue.post: 0, or err_q_full in *err */
static int queue_post(omnifw_image *im, int msg, long long *err) {
    TRY(charge(im, im->p[P_os_call]));
    *err = 0;
    int w = highest_waiter(im, E_QUEUE);
    if (w >= 0) {
        wake(im, w, res_of(0, 0, msg));
        return 0;
    }
    if (im->q_len >= im->p[P_queue_size]) {
        *err = im->p[P_err_q_full];
        return 0;
    }
    im->q[(im->q_head + im->q_len) % im->p[P_queue_size]] = msg;
    im->q_len++;
    return 0;
}

/* Kernel.OSTimeTick (no periodic task in the app) */
static int time_tick(omnifw_image *im) {
    TRY(charge(im, im->p[P_tick_cost]));
    im->os_time++;
    long long c;
    TRY(now(im, &c));
    for (int i = 0; i < NTASK; i++) {      /* base priority order */
        tcb *t = &im->t[i];
        if (t->dly) {
            t->dly--;
            if (t->dly == 0 && t->state == ST_PEND)
                make_ready(im, i, fail_result(im->p[P_err_timeout]));
        }
    }
    if (im->os_time % im->p[P_stat_ticks] == 0) {
        flush(im, c);                       /* (no time passed since c) */
        long long span = c - im->win_start;
        if (span > 0) {
            long long idle = im->t[T_IDLE].cycles - im->win_idle;
            im->cpu_window = 100.0 * (1.0 - (double)idle / (double)span);
        }
        im->win_start = c;
        im->win_idle = im->t[T_IDLE].cycles;
    }
    return 0;
}

/* Kernel._switch */
static int switch_to(omnifw_image *im, int nxt, long long *c) {
    int prev = im->cur;
    int reason = im->from_isr ? WHY_ISR : im->why;
    if (prev < 0) reason = WHY_START;
    long long *e = ring_push(&im->trace);
    e[0] = *c;
    e[1] = prev;
    e[2] = nxt;
    e[3] = reason;
    if (im->owner != OWN_OS) {
        flush(im, *c);
        im->owner = OWN_OS;
    }
    long long n = im->from_isr ? im->p[P_int_ctx_sw] : im->p[P_ctx_sw];
    if (n > 0) {
        TRY(charge(im, n));
        *c += n;
    }
    im->from_isr = 0;
    im->why = WHY_SCHED;
    im->cur = nxt;
    im->t[nxt].runs++;
    im->ctx_sw_ctr++;
    flush(im, *c);
    im->owner = nxt;
    return 0;
}

/* -- the app's code (firmware/app.py App) --------------------------------------------- */

static long long field(unsigned w, long long shift, long long mask, long long sign) {
    return (((long long)(w >> shift) & mask) ^ sign) - sign;
}

/* the ISR's body (App._isr), up to its closing compute, which it charges */
static int isr(omnifw_image *im) {
    long long *p = im->p;
    im->isr_m += p[P_isr_cycles];
    im->isr_m += p[P_intc_call];
    unsigned pend;
    TRY(rd(im, (unsigned)p[P_intc_pending], &pend));
    long long c;
    if (pend >> p[P_irq_timer] & 1) {
        im->isr_m += p[P_timer_call];
        TRY(wr(im, (unsigned)p[P_timer_status], 0));
        TRY(time_tick(im));
        TRY(now(im, &c));
        if (im->busy) {
            im->overruns++;
            long long *e = ring_push(&im->overrun);
            e[0] = c;
            e[1] = im->jobs;
            TRY(flag_post(im, p[P_ev_overrun]));
        } else {
            im->release_cycle = c;
            im->busy = 1;
            TRY(sem_post(im));
        }
    }
    if (pend >> p[P_irq_qep] & 1) {
        im->isr_m += p[P_qep_call];
        unsigned w;
        TRY(rd(im, (unsigned)p[P_qep_irq_pending], &w));
        long long chans = (long long)(w >> p[P_qep_irq_shift]) & p[P_qep_irq_mask];
        for (int ch = 0; ch < im->nch; ch++) {
            if (!(chans >> ch & 1)) continue;
            unsigned f;
            im->isr_m += p[P_qep_call];
            TRY(rd(im, im->qflags[ch], &f));
            im->isr_m += p[P_qep_call];
            if (f > (unsigned long long)p[P_qep_all_flags]) {
                char m[128];
                snprintf(m, sizeof m, "QEP flag mask %u, expected an integer in 0..%lld", f,
                         p[P_qep_all_flags]);
                return fail(im, OMNIFW_IMAGE_BAD, m);
            }
            TRY(wr(im, im->qflags[ch], f));
            TRY(now(im, &c));
            long long *e = ring_push(&im->qep);
            e[0] = c;
            e[1] = ch;
            e[2] = f;
            if (f & p[P_qep_perr_bit]) {
                im->perr_mask |= 1LL << ch;
                long long *q = ring_push(&im->perr);
                q[0] = c;
                q[1] = ch;
            }
        }
        TRY(flag_post(im, p[P_ev_qep]));
    }
    if (pend >> p[P_irq_wd] & 1) {
        if (im->watchdog_irq < 0) {
            TRY(now(im, &c));
            im->watchdog_irq = c;
        }
        im->isr_m += p[P_intc_call];
        im->enable_mask &= ~(1LL << p[P_irq_wd]);
        TRY(wr(im, (unsigned)p[P_intc_enable], (unsigned)im->enable_mask));
        TRY(flag_post(im, p[P_ev_watchdog]));
    }
    long long m = im->isr_m;
    im->isr_m = 0;
    return charge(im, m);
}

typedef struct {
    int kind, event;
    long long n;                        /* compute: cycles; pend: timeout */
} request;

static request compute(long long n) {
    request r = {R_COMPUTE, -1, n};
    return r;
}

static request pend(int e, long long timeout) {
    request r = {R_PEND, e, timeout};
    return r;
}

/* App._control_task between two of its yields */
static int control_task(omnifw_image *im, result in, request *req) {
    long long *p = im->p;
    double *rec = im->bld;
    (void)in;
    switch (im->t[T_CONTROL].pc) {
    case 0:
        im->t[T_CONTROL].pc = 1;
        *req = pend(E_SEM, 0);
        return 0;
    case 1: {
        im->release = im->release_cycle;
        TRY(now(im, &im->snap_cycle));
        /* QEP.snapshot */
        im->ctl_m += p[P_snap_cycles];
        TRY(wr(im, (unsigned)p[P_qep_latch], (unsigned)p[P_qep_latch_word]));
        unsigned w[3 * MAXCH];
        for (int i = 0; i < 3 * im->nch; i++) TRY(rd(im, im->snap[i], &w[i]));
        unsigned old[3], now_[3];          /* COdometry: the counts modulo 2^32 */
        for (int i = 0; i < 3; i++) {
            old[i] = (unsigned)(im->pose_counts[i] & 0xFFFFFFFFLL);
            im->pose_counts[i] = field(w[3 * i], p[P_pos_shift], p[P_pos_mask], p[P_pos_sign]);
            now_[i] = (unsigned)(im->pose_counts[i] & 0xFFFFFFFFLL);
        }
        /* COdometry.update, CVelocityEstimator.update, CPoseRate */
        omnifw_odometry_update(im->odo_m, im->odo, im->pose, old, now_, im->delta);
        im->odo_updates++;
        omnifw_velocity_delta((float)im->r[P_vel_k], (float)im->r[P_vel_a],
                              (int)p[P_vel_filtered], im->delta, im->V);
        omnifw_meas meas;
        omnifw_pose_rate(im->rate_m, im->pose[2], im->V, (float)im->r[P_L], (float)im->r[P_S3],
                         (float)im->r[P_two_thirds], meas.pose_rate);
        /* the law (CController.update with the C trajectory) */
        im->tsec = (double)(im->snap_cycle - p[P_time_origin]) / (double)p[P_clock_hz];
        memcpy(meas.pose, im->pose, sizeof meas.pose);
        memcpy(meas.wheel_speed, im->V, sizeof meas.wheel_speed);
        omnifw_control_step(im->ctrl, im->traj, (float)im->tsec, &meas, &im->out);
        for (int i = 0; i < 3; i++) {
            rec[5 + i] = (double)im->pose_counts[i];
            rec[8 + i] = (double)im->pose[i];
            rec[11 + i] = (double)meas.pose_rate[i];
            rec[14 + i] = (double)im->V[i];
        }
        im->t[T_CONTROL].pc = 2;
        im->ctl_m += p[P_law_cycles];
        long long m = im->ctl_m;
        im->ctl_m = 0;
        *req = compute(m);
        return 0;
    }
    case 2: {
        /* DAC.write_volts([u / gain for u in U]) */
        im->ctl_m += p[P_volts_cycles];
        long long q[3];
        for (int i = 0; i < 3; i++) {
            double x = (double)im->out.U[i] / im->r[P_gain];
            if (!isfinite(x)) {
                char m[128];
                snprintf(m, sizeof m, "DAC voltage %.17g, expected a finite number", x);
                return fail(im, OMNIFW_IMAGE_BAD, m);
            }
            double v = floor(x / im->r[P_dac_lsb] + 0.5);
            q[i] = v < (double)p[P_dac_lo] ? p[P_dac_lo] : v > (double)p[P_dac_hi] ? p[P_dac_hi]
                                                                                  : (long long)v;
        }
        im->ctl_m += p[P_values_cycles];
        for (int i = 0; i < 3; i++)
            TRY(wr(im, im->dac[i],
                   (unsigned)(((unsigned long long)q[i] & (unsigned long long)p[P_dac_req_mask])
                              << p[P_dac_req_shift])));
        if (p[P_dac_sim]) TRY(wr(im, im->dac[3], (unsigned)p[P_dac_update_word]));
        long long dac_cycle;
        TRY(now(im, &dac_cycle));
        im->jobs++;
        *(long long *)ring_push(&im->control) = dac_cycle - im->release;
        /* the record (TELEMETRY_FIELDS) */
        rec[0] = (double)im->jobs;
        rec[1] = (double)im->release;
        rec[2] = (double)im->snap_cycle;
        rec[3] = (double)dac_cycle;
        rec[4] = im->tsec;
        for (int i = 0; i < 3; i++) {
            rec[17 + i] = (double)im->out.ref_pose[i];
            rec[20 + i] = (double)im->out.Ze[i];
            rec[23 + i] = (double)im->out.U[i];
            rec[26 + i] = (double)im->out.U_demand[i];
            rec[29 + i] = (double)q[i];
            rec[32 + i] = (double)im->out.est[i];
        }
        rec[35] = (double)im->overruns;
        memcpy(im->rec, rec, sizeof im->rec);
        im->have_last = 1;
        int slot = im->pool_next;
        memcpy(im->pool + (size_t)slot * REC, rec, sizeof(double) * REC);
        long long err;
        TRY(queue_post(im, slot, &err));
        if (err != 0) im->dropped++;            /* the slot is free again */
        else im->pool_next = (im->pool_next + 1) % im->pool_len;
        im->t[T_CONTROL].pc = 3;
        im->ctl_m += p[P_record_cycles];
        long long m = im->ctl_m;
        im->ctl_m = 0;
        *req = compute(m);
        return 0;
    }
    default:
        im->busy = 0;
        im->t[T_CONTROL].pc = 1;
        *req = pend(E_SEM, 0);
        return 0;
    }
}

/* App._supervisor_task (supervise off, no link) between two of its yields */
static int supervisor_task(omnifw_image *im, result in, request *req) {
    long long *p = im->p;
    tcb *t = &im->t[T_SUPERVISOR];
    if (t->pc == 1) {
        im->sup_m += p[P_sup_cycles];
        if (im->wd_fault_cycle < 0 && im->jobs > im->kicked_at_job) {
            im->sup_m += p[P_wd_call];              /* Watchdog.kick */
            TRY(wr(im, (unsigned)p[P_wd_key], (unsigned)p[P_wd_kick_word]));
            im->kicks++;
            im->kicked_at_job = im->jobs;
        }
        if (in.err != p[P_err_timeout] && in.flags) {
            if (in.flags & p[P_ev_qep]) {
                /* while self.qep_events: popleft(), counted per flag name */
                long long from = im->qep.total - im->qep.cap;
                if (from < im->qep_taken) from = im->qep_taken;
                for (long long k = from; k < im->qep.total; k++) {
                    const long long *e = (const long long *)(im->qep.buf +
                        (size_t)(k % im->qep.cap) * (size_t)im->qep.size);
                    for (int b = 0; b < NFLAGS; b++)
                        if (e[2] >> b & 1) im->flag_counts[b * im->nch + e[1]]++;
                    if ((e[2] & p[P_qep_wd_bit]) && im->qep_wd_cycle < 0) {
                        im->qep_wd_cycle = e[0];
                        im->qep_wd_ch = e[1];
                    }
                }
                im->qep_taken = im->qep.total;
                for (int ch = 0; ch < im->nch; ch++) {  /* QEP.phase_errors */
                    unsigned v;
                    im->sup_m += p[P_qep_call];
                    TRY(rd(im, im->qperr[ch], &v));
                    im->phase_errors[ch] = v;
                }
            }
            if (in.flags & p[P_ev_watchdog]) {
                unsigned v;                             /* Watchdog.status */
                im->sup_m += p[P_wd_call];
                TRY(rd(im, (unsigned)p[P_wd_status], &v));
                if ((v >> p[P_wd_fault_shift] & 1) && im->wd_fault_cycle < 0) {
                    TRY(now(im, &im->wd_fault_cycle));
                    im->wd_fault_timeout = v >> p[P_wd_timeout_shift] & 1;
                }
            }
        }
        long long m = im->sup_m;
        im->sup_m = 0;
        t->pc = 0;
        *req = compute(m);
        return 0;
    }
    t->pc = 1;
    *req = pend(E_FLAGS, p[P_kick_ticks]);
    return 0;
}

/* App._telemetry_task between two of its yields */
static int telemetry_task(omnifw_image *im, result in, request *req) {
    tcb *t = &im->t[T_TELEMETRY];
    if (t->pc == 1) {
        if (in.msg < 0) return fail(im, OMNIFW_IMAGE_BAD, "telemetry: no record");
        memcpy(ring_push(&im->records), im->pool + (size_t)in.msg * REC, sizeof(double) * REC);
        t->pc = 0;
        *req = compute(im->p[P_telemetry_cycles]);
        return 0;
    }
    t->pc = 1;
    *req = pend(E_QUEUE, 0);
    return 0;
}

/* Kernel._pend */
static int pend_on(omnifw_image *im, int i, request rq) {
    TRY(charge(im, im->p[P_os_call]));
    result r;
    if (try_event(im, rq.event, &r)) {
        im->t[i].send = r;
        im->t[i].has_send = 1;
        return 0;
    }
    block(im, i);
    im->t[i].pend_on = rq.event;
    im->t[i].dly = rq.n;
    im->waiters[rq.event][im->nwait[rq.event]++] = i;
    im->why = rq.event == E_SEM ? WHY_SEMPEND : rq.event == E_QUEUE ? WHY_QPEND : WHY_FLAGPEND;
    return 0;
}

/* Kernel._step */
static int step(omnifw_image *im, int i, long long c) {
    tcb *t = &im->t[i];
    set_owner(im, i, c);
    if (t->pend_on >= 0) unlist(im, i);
    result in = t->has_send ? t->send : res_of(0, 0, -1);
    t->has_send = 0;
    request rq;
    int e = i == T_CONTROL ? control_task(im, in, &rq) : i == T_SUPERVISOR ?
        supervisor_task(im, in, &rq) : telemetry_task(im, in, &rq);
    if (e) return e;
    if (rq.kind == R_COMPUTE) {
        t->compute_left = rq.n;
        return 0;
    }
    return pend_on(im, i, rq);
}

/* Kernel._interrupt */
static int interrupt(omnifw_image *im, long long *c) {
    set_owner(im, OWN_ISR, *c);
    im->int_nesting++;
    im->int_ctr++;
    TRY(charge(im, im->p[P_int_enter]));
    TRY(isr(im));
    TRY(charge(im, im->p[P_int_exit]));
    im->int_nesting--;
    if (im->cur >= 0 && im->hi != im->cur) im->from_isr = 1;
    TRY(now(im, c));
    set_owner(im, im->cur >= 0 ? im->cur : OWN_OS, *c);
    return 0;
}

/* Kernel.run_until */
static int run_until(omnifw_image *im, long long end) {
    long long c;
    TRY(now(im, &c));
    while (c < end) {
        int irq = im->pf.irq(im->pf.ctx);
        if (irq < 0) return fail(im, OMNIFW_IMAGE_PLATFORM, "platform irq() failed");
        if (irq) {
            TRY(interrupt(im, &c));
            continue;
        }
        int t = im->hi;
        if (t != im->cur) {
            TRY(switch_to(im, t, &c));
            continue;
        }
        long long got;
        if (t == T_IDLE) {
            set_owner(im, t, c);
            TRY(adv(im, end - c, &got));
            c += got;
        } else if (im->t[t].compute_left) {
            set_owner(im, t, c);
            long long n = im->t[t].compute_left;
            TRY(adv(im, n < end - c ? n : end - c, &got));
            im->t[t].compute_left = n - got;
            c += got;
        } else {
            TRY(step(im, t, c));
            TRY(now(im, &c));
        }
    }
    flush(im, c);
    return 0;
}

int omnifw_image_run(omnifw_image *im, long long start, long long period, long long k0,
                     long long k1, long long *cycles, double *xs, int nstate, long long *done) {
    *done = 0;
    if (im->error) return im->error;
    for (long long k = k0; k < k1; k++) {
        int e = run_until(im, start + (k + 1) * period);
        if (!e) e = now(im, &cycles[k - k0]);
        if (!e && im->pf.state(im->pf.ctx, xs + (size_t)(k - k0) * (size_t)nstate) < 0)
            e = fail(im, OMNIFW_IMAGE_PLATFORM, "platform state() failed");
        if (e) {
            flush(im, im->mark);
            return e;
        }
        ++*done;
    }
    return 0;
}

/* -- creation and results ------------------------------------------------------------- */

omnifw_image *omnifw_image_new(const omnifw_platform *pf, const long long *ints, int ni,
                               const double *reals, int nr, const unsigned *snap,
                               const unsigned *flags, const unsigned *perr,
                               const unsigned *dac, const float *odo, int nodo,
                               const omnifw_libm *odo_libm, const omnifw_libm *rate_libm,
                               omnifw_ctrl *ctrl, const omnifw_traj *traj) {
    if (!pf || ni != N_INTS || nr != N_REALS || nodo < 0 || nodo > 16 || !ctrl || !traj)
        return 0;
    long long nch = ints[P_qep_channels];
    if (nch < 3 || nch > MAXCH || ints[P_queue_size] < 1 || ints[P_queue_size] > 1 << 20 ||
        ints[P_stat_ticks] < 1)
        return 0;
    for (int i = P_trace_len; i <= P_records_len; i++)
        if (ints[i] < 1) return 0;
    omnifw_image *im = calloc(1, sizeof *im);
    if (!im) return 0;
    im->pf = *pf;
    memcpy(im->p, ints, sizeof im->p);
    memcpy(im->r, reals, sizeof im->r);
    im->nch = (int)nch;
    memcpy(im->snap, snap, sizeof(unsigned) * 3 * (size_t)nch);
    memcpy(im->qflags, flags, sizeof(unsigned) * (size_t)nch);
    memcpy(im->qperr, perr, sizeof(unsigned) * (size_t)nch);
    memcpy(im->dac, dac, sizeof im->dac);
    memcpy(im->odo, odo, sizeof(float) * (size_t)nodo);
    im->odo_m = odo_libm;
    im->rate_m = rate_libm;
    im->ctrl = ctrl;
    im->traj = traj;
    const long long prio[NTASK] = {ints[P_prio_control], ints[P_prio_supervisor],
                                   ints[P_prio_telemetry], ints[P_prio_idle]};
    for (int i = 0; i < NTASK; i++) {
        im->t[i].prio = (int)prio[i];
        im->t[i].state = ST_READY;
        im->t[i].pend_on = -1;
    }
    im->cur = -1;
    im->owner = OWN_OS;
    im->why = WHY_START;
    im->cpu_window = NAN;
    im->q = calloc((size_t)ints[P_queue_size], sizeof(int));
    im->pool_len = (int)ints[P_queue_size] + 2;
    im->pool = calloc((size_t)im->pool_len, sizeof(double) * REC);
    im->kicked_at_job = -1;
    im->release_cycle = -1;
    im->watchdog_irq = im->wd_fault_cycle = im->qep_wd_cycle = -1;
    im->wd_fault_timeout = im->qep_wd_ch = -1;
    im->enable_mask = ints[P_intc_enable_mask];
    im->pose_counts[0] = ints[P_count0];
    im->pose_counts[1] = ints[P_count1];
    im->pose_counts[2] = ints[P_count2];
    im->pose[0] = (float)reals[P_x0];
    im->pose[1] = (float)reals[P_y0];
    im->pose[2] = (float)reals[P_theta0];
    im->V[0] = (float)reals[P_v0];
    im->V[1] = (float)reals[P_v1];
    im->V[2] = (float)reals[P_v2];
    long long c = pf->now(pf->ctx);
    im->os_cycles = ints[P_os_cycles0];     /* the kernel's accounts so far */
    im->isr_cycles = ints[P_isr_cycles0];
    im->mark = ints[P_mark0];
    im->win_start = ints[P_win_start0];
    rescan(im);
    if (!im->q || !im->pool || c < 0 ||
        !ring_init(&im->records, ints[P_records_len], sizeof(double) * REC) ||
        !ring_init(&im->trace, ints[P_trace_len], 4 * sizeof(long long)) ||
        !ring_init(&im->control, ints[P_control_len], sizeof(long long)) ||
        !ring_init(&im->overrun, ints[P_overrun_len], 2 * sizeof(long long)) ||
        !ring_init(&im->qep, ints[P_qep_len], 3 * sizeof(long long)) ||
        !ring_init(&im->perr, ints[P_perr_len], 2 * sizeof(long long))) {
        omnifw_image_free(im);
        return 0;
    }
    return im;
}

void omnifw_image_free(omnifw_image *im) {
    if (!im) return;
    free(im->q);
    free(im->pool);
    free(im->records.buf);
    free(im->trace.buf);
    free(im->control.buf);
    free(im->overrun.buf);
    free(im->qep.buf);
    free(im->perr.buf);
    free(im);
}

void omnifw_image_counters(const omnifw_image *im, long long *out, double *cpu_window) {
    const long long v[N_COUNTERS] = {
        im->os_time, im->ctx_sw_ctr, im->int_ctr, im->isr_cycles, im->os_cycles, im->mark,
        im->owner, im->cur, im->why, im->from_isr, im->win_start, im->win_idle, im->jobs,
        im->overruns, im->dropped, im->kicks, im->kicked_at_job, im->busy, im->release_cycle,
        im->watchdog_irq, im->wd_fault_cycle, im->wd_fault_timeout, im->qep_wd_cycle,
        im->qep_wd_ch, im->perr_mask, im->sem_count, im->flags, im->q_len, im->odo_updates,
        im->delta[0], im->delta[1], im->delta[2], im->pose_counts[0], im->pose_counts[1],
        im->pose_counts[2], im->reads, im->writes, im->qep_taken};
    memcpy(out, v, sizeof v);
    *cpu_window = im->cpu_window;
}

void omnifw_image_tasks(const omnifw_image *im, long long out[4][4]) {
    for (int i = 0; i < NTASK; i++) {
        out[i][0] = im->t[i].state;
        out[i][1] = im->t[i].runs;
        out[i][2] = im->t[i].cycles;
        out[i][3] = im->t[i].dly;
    }
}

int omnifw_image_last_record(const omnifw_image *im, double *out) {
    if (!im->have_last) return 0;
    memcpy(out, im->rec, sizeof im->rec);
    return 1;
}

void omnifw_image_qep_counts(const omnifw_image *im, long long *flag_counts,
                             long long *phase_errors) {
    memcpy(flag_counts, im->flag_counts, sizeof(long long) * NFLAGS * (size_t)im->nch);
    memcpy(phase_errors, im->phase_errors, sizeof(long long) * (size_t)im->nch);
}

void omnifw_image_dead_reckoning(const omnifw_image *im, double out[6]) {
    for (int i = 0; i < 3; i++) {
        out[i] = (double)im->pose[i];
        out[3 + i] = (double)im->V[i];
    }
}
