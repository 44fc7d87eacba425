/* The controller object, the libm tables and the pieces the laws share
 * (firmware/control/common.py, firmware/kinematics.py). */
#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

const float omnifw_nan = NAN;

/* numpy's float32 remainder (npy_divmodf), the Python's `%`: the floor modulo */
float omnifw_remainder(float a, float b)
{
    float mod = fmodf(a, b);
    if (mod != 0.0f) {
        if ((b < 0.0f) != (mod < 0.0f))
            mod += b;
    } else {
        mod = copysignf(0.0f, b);
    }
    return mod;
}

/* ---------------------------------------------------------------- libm */

/* the phase wrap before a sine or cosine: an argument beyond pi is taken
 * back to [-pi, pi) (wrap_arg, the Python's common._wrap_arg), so that
 * the single-precision sinf and cosf stay on their short argument
 * reduction (fdlibm's Payne-Hanek path above 2^7 pi/2 = 201 rad costs ten
 * times as much; the reference phase 0.2 t passes it after 1,005 s) */
static float wrap_arg(float x)
{
    const float pi = (float)3.14159265358979323846, two_pi = (float)6.28318530717958647692;
    return fabsf(x) > pi ? omnifw_remainder(x + pi, two_pi) - pi : x;
}

static float t_sin(float x) { return sinf(wrap_arg(x)); }
static float t_cos(float x) { return cosf(wrap_arg(x)); }
static float t_atan2(float y, float x) { return atan2f(y, x); }
static float t_tanh(float x) { return tanhf(x); }
static float t_sqrt(float x) { return sqrtf(x); }

/* the Python float32 build: the double function of the float argument,
 * rounded, but tanh, which the Python takes from the host's tanhf too
 * (fdlibm's algorithm in glibc and newlib alike: up to 2 ulp from the
 * correctly rounded value, so it cannot be the double one rounded) */
static float h_sin(float x) { return (float)sin((double)wrap_arg(x)); }
static float h_cos(float x) { return (float)cos((double)wrap_arg(x)); }
static float h_atan2(float y, float x) { return (float)atan2((double)y, (double)x); }
static float h_sqrt(float x) { return (float)sqrt((double)x); }

static const omnifw_libm TARGET = {t_sin, t_cos, t_atan2, t_tanh, t_sqrt};
static const omnifw_libm HOST = {h_sin, h_cos, h_atan2, t_tanh, h_sqrt};

/* "checked": the target's result, each call compared with the host's (the
 * tests' per-call ulp count; one set of counters, not for threads) */
static long stats_calls, stats_differ, stats_max_ulp;

static long long ordered(float f)
{
    int i;
    memcpy(&i, &f, sizeof i);
    return i < 0 ? (long long)INT_MIN - i : i;
}

static float checked(float t, float h)
{
    long long d = ordered(t) - ordered(h);
    d = d < 0 ? -d : d;
    stats_calls++;
    if (d) {
        stats_differ++;
        if (d > stats_max_ulp)
            stats_max_ulp = (long)d;
    }
    return t;
}

static float c_sin(float x) { return checked(TARGET.sin(x), HOST.sin(x)); }
static float c_cos(float x) { return checked(TARGET.cos(x), HOST.cos(x)); }
static float c_atan2(float y, float x) { return checked(TARGET.atan2(y, x), HOST.atan2(y, x)); }
static float c_tanh(float x) { return checked(TARGET.tanh(x), HOST.tanh(x)); }
static float c_sqrt(float x) { return checked(TARGET.sqrt(x), HOST.sqrt(x)); }
static const omnifw_libm CHECKED = {c_sin, c_cos, c_atan2, c_tanh, c_sqrt};

void omnifw_libm_stats(long out[3], int reset)
{
    out[0] = stats_calls;
    out[1] = stats_differ;
    out[2] = stats_max_ulp;
    if (reset)
        stats_calls = stats_differ = stats_max_ulp = 0;
}

const omnifw_libm *omnifw_libm_get(const char *mode)
{
    if (mode && !strcmp(mode, "target"))
        return &TARGET;
    if (mode && !strcmp(mode, "host"))
        return &HOST;
    if (mode && !strcmp(mode, "checked"))
        return &CHECKED;
    return 0;
}

#ifndef OMNIFW_SOURCE_HASH
#define OMNIFW_SOURCE_HASH "unknown"
#endif

/* with its marker, so that firmware/c/__init__.py finds it in the file */
static const char SOURCE_HASH[] = "OMNIFW_SRC=" OMNIFW_SOURCE_HASH;

const char *omnifw_source_hash(void)
{
    return SOURCE_HASH + 11;
}

float omnifw_libm_call(const char *mode, const char *name, float a, float b)
{
    const omnifw_libm *m = omnifw_libm_get(mode);
    if (!m || !name)
        return omnifw_nan;
    if (!strcmp(name, "sin"))
        return m->sin(a);
    if (!strcmp(name, "cos"))
        return m->cos(a);
    if (!strcmp(name, "atan2"))
        return m->atan2(a, b);
    if (!strcmp(name, "tanh"))
        return m->tanh(a);
    if (!strcmp(name, "sqrt"))
        return m->sqrt(a);
    return omnifw_nan;
}

/* ---------------------------------------------------------- the registry */

static const omnifw_law *const LAWS[] = {
    &omnifw_law_adaptive, &omnifw_law_improved, &omnifw_law_polar, &omnifw_law_cartesian,
};
#define NLAWS ((int)(sizeof LAWS / sizeof LAWS[0]))

static const omnifw_law *find_law(const char *name)
{
    for (int i = 0; name && i < NLAWS; i++)
        if (!strcmp(LAWS[i]->name, name))
            return LAWS[i];
    return 0;
}

static const char COMMON_NAMES[] = COMMON_PARAMS(OMNIFW_PATH);

/* a controller's whole list: the common part, then its own */
static char *law_names[NLAWS];

static const char *law_param_names(const omnifw_law *law)
{
    for (int i = 0; i < NLAWS; i++) {
        if (LAWS[i] != law)
            continue;
        if (!law_names[i]) {
            size_t a = strlen(COMMON_NAMES), b = strlen(law->params);
            char *s = malloc(a + b + 1);
            if (!s)
                return 0;
            memcpy(s, COMMON_NAMES, a);
            memcpy(s + a, law->params, b + 1);
            law_names[i] = s;
        }
        return law_names[i];
    }
    return 0;
}

const char *omnifw_param_names(const char *name)
{
    const omnifw_law *law = find_law(name);
    if (law)
        return law_param_names(law);
    if (name && !strcmp(name, "odometry"))
        return omnifw_odometry_param_names();
    return omnifw_traj_param_names(name);
}

const char *omnifw_controllers(void)
{
    static char list[128];
    if (!list[0]) {
        for (int i = 0; i < NLAWS; i++) {
            if (i)
                strcat(list, ";");
            strcat(list, LAWS[i]->name);
        }
    }
    return list;
}

omnifw_ctrl *omnifw_ctrl_new(const char *name, const double *params, int n, const char *libm)
{
    const omnifw_law *law = find_law(name);
    const omnifw_libm *m = omnifw_libm_get(libm);
    if (!law || !m || n != C_N + law->nparams || n > OMNIFW_MAX_PARAMS)
        return 0;
    omnifw_ctrl *c = calloc(1, sizeof *c);
    if (!c)
        return 0;
    c->law = law;
    c->m = m;
    for (int i = 0; i < n; i++)
        c->p[i] = (float)params[i];     /* F(v): every parameter rounded on entry */
    omnifw_ctrl_reset(c);
    return c;
}

void omnifw_ctrl_free(omnifw_ctrl *c)
{
    free(c);
}

void omnifw_ctrl_reset(omnifw_ctrl *c)
{
    memset(c->state, 0, sizeof c->state);
    if (c->law->state0 >= 0)
        for (int i = 0; i < c->law->nstate; i++)
            c->state[i] = c->p[C_N + c->law->state0 + i];
    c->has_phi_prev = 0;
    c->phi_prev = 0.0f;
}

int omnifw_ctrl_state(const omnifw_ctrl *c, double *out)
{
    for (int i = 0; i < c->law->nstate; i++)
        out[i] = c->state[i];
    return c->law->nstate;
}

int omnifw_ctrl_set_state(omnifw_ctrl *c, const double *s, int n)
{
    if (n != c->law->nstate)
        return -1;
    for (int i = 0; i < n; i++)
        c->state[i] = (float)s[i];
    return 0;
}

/* Controller.update: the output from the current state, then
 * state_i += dt * state_dot_i */
void omnifw_ctrl_update(omnifw_ctrl *c, const omnifw_ref *ref, const omnifw_meas *m,
                        omnifw_out *out)
{
    float r[5][3], q[3][3], sdot[OMNIFW_MAX_STATE];
    const float *rs[5] = {ref->Zd, ref->dZd, ref->ddZd, ref->pose, ref->pose_rate};
    const float *ms[3] = {m->pose, m->pose_rate, m->wheel_speed};
    for (int i = 0; i < 5; i++)
        for (int j = 0; j < 3; j++)
            r[i][j] = rs[i][j];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            q[i][j] = ms[i][j];
    for (int i = 0; i < 3; i++) {
        out->est[i] = out->eta[i] = out->v_cmd[i] = omnifw_nan;
        out->ref_pose[i] = r[3][i];
        out->Zd[i] = r[0][i];
    }
    c->law->law(c, (const float (*)[3])r, (const float (*)[3])q, out, sdot);
    float dt = c->p[C_DT];
    for (int i = 0; i < c->law->nstate; i++)
        c->state[i] = c->state[i] + dt * sdot[i];
}

void omnifw_control_step(omnifw_ctrl *c, const omnifw_traj *tr, float t,
                         const omnifw_meas *m, omnifw_out *out)
{
    omnifw_ref ref;
    omnifw_traj_at(tr, t, &ref);
    omnifw_ctrl_update(c, &ref, m, out);
}

/* ---------------------------------------------------------- shared pieces */

int omnifw_polar_measure(omnifw_ctrl *c, const float pose[3], const float rate[3],
                         float phi_ref, float Z[3], float Zdot[3])
{
    const float *p = c->p;
    float x = pose[0], y = pose[1];
    float xd = rate[0], yd = rate[1];
    float r = c->m->sqrt(x * x + y * y);
    float r_eps = p[C_R_EPS];
    int clamped = r < r_eps;
    float prev = c->has_phi_prev ? c->phi_prev : phi_ref;
    float phi;
    if (!clamped) {
        float pi = p[C_PI];
        phi = prev + (omnifw_remainder(c->m->atan2(y, x) - prev + pi, p[C_TWO_PI]) - pi);
    } else {
        phi = prev;
    }
    c->phi_prev = phi;
    c->has_phi_prev = 1;
    float re = r_eps > r ? r_eps : r;
    Z[0] = re;
    Z[1] = phi;
    Z[2] = pose[2];
    Zdot[0] = (x * xd + y * yd) / re;             /* kin.polar_rates */
    Zdot[1] = (x * yd - y * xd) / (re * re);
    Zdot[2] = rate[2];
    return clamped;
}

void omnifw_wheel_pi(const float v_cmd[3], const float v_meas[3], const float integ[3],
                     float kp, float ki, float kff, int conditional, float um, float U[3],
                     float Ud[3], float idot[3])
{
    for (int i = 0; i < 3; i++) {
        float vc = v_cmd[i];
        float e = vc - v_meas[i];
        float ud = kp * e + ki * integ[i] + kff * vc;
        U[i] = omnifw_clip(ud, um);
        Ud[i] = ud;
        if (conditional && omnifw_abs(ud) > um &&
            ((e > 0.0f && ud > 0.0f) || (e < 0.0f && ud < 0.0f)))
            e = 0.0f;                   /* on the rail and the error pushes further */
        idot[i] = e;
    }
}

void omnifw_adaptive_out(const omnifw_ctrl *c, const float Ud[3], const float Z[3],
                         const float Ze[3], const float eta[3], int clamped, omnifw_out *out)
{
    float um = c->p[C_UM];
    for (int i = 0; i < 3; i++) {
        out->U_demand[i] = Ud[i];
        out->U[i] = omnifw_clip(Ud[i], um);
        out->Z[i] = Z[i];
        out->Ze[i] = Ze[i];
        out->eta[i] = eta[i];
        out->est[i] = c->state[i];
    }
    out->clamped = clamped;
}
