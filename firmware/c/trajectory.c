/* The reference trajectory (firmware/trajectory.py PolarTrajectory.at_float32
 * and the pieces' eval_float32), in single precision: a polar curve r(phi)
 * and two time laws phi(t), theta(t). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

/* a piece: (value, first, second derivative) at x from its parameters */
typedef void (*piece_fn)(const omnifw_libm *m, const float *p, float x, float out[3]);

typedef struct {
    const char *name;      /* the Python class */
    const char *params;    /* its fields, in the order eval takes them */
    int nparams;
    int curve;             /* a curve r(phi) (else a time law) */
    piece_fn eval;
} piece;

static void limacon(const omnifw_libm *m, const float *p, float phi, float o[3])
{
    float a = p[0], b = p[1];
    float c = m->cos(phi);
    o[0] = a + b * c;
    o[1] = -b * m->sin(phi);
    o[2] = -b * c;
}

static void rose(const omnifw_libm *m, const float *p, float phi, float o[3])
{
    float a = p[0], b = p[1], k = p[2];
    float kp = k * phi;
    float c = m->cos(kp);
    o[0] = a + b * c;
    o[1] = -b * k * m->sin(kp);
    o[2] = -b * (k * k) * c;
}

static void archimedes(const omnifw_libm *m, const float *p, float phi, float o[3])
{
    (void)m;
    o[0] = p[0] * phi + p[1];
    o[1] = p[0];
    o[2] = 0.0f;
}

static void linear(const omnifw_libm *m, const float *p, float t, float o[3])
{
    (void)m;
    o[0] = p[0] + p[1] * t;
    o[1] = p[1];
    o[2] = 0.0f;
}

/* ConstantRadius (r0) and Constant (q0) */
static void constant(const omnifw_libm *m, const float *p, float x, float o[3])
{
    (void)m, (void)x;
    o[0] = p[0];
    o[1] = 0.0f;
    o[2] = 0.0f;
}

static const piece PIECES[] = {
    {"Limacon", "a;b;", 2, 1, limacon},
    {"Rose", "a;b;k;", 3, 1, rose},
    {"Archimedes", "a;b;", 2, 1, archimedes},
    {"ConstantRadius", "r0;", 1, 1, constant},
    {"Linear", "q0;rate;", 2, 0, linear},
    {"Constant", "q0;", 1, 0, constant},
};
#define NPIECES ((int)(sizeof PIECES / sizeof PIECES[0]))
#define MAX_PIECE_PARAMS 3

static const piece *find_piece(const char *name)
{
    for (int i = 0; name && i < NPIECES; i++)
        if (!strcmp(PIECES[i].name, name))
            return &PIECES[i];
    return 0;
}

const char *omnifw_traj_param_names(const char *name)
{
    const piece *pc = find_piece(name);
    return pc ? pc->params : 0;
}

struct omnifw_traj {
    const piece *pc[3];                 /* curve, phi, theta */
    const omnifw_libm *m;
    float p[3][MAX_PIECE_PARAMS];
};

omnifw_traj *omnifw_traj_new(const char *curve, const double *cp, int nc,
                             const char *phi, const double *pp, int np_,
                             const char *theta, const double *tp, int nt, const char *libm)
{
    const char *names[3] = {curve, phi, theta};
    const double *ps[3] = {cp, pp, tp};
    int ns[3] = {nc, np_, nt};
    omnifw_traj tr;
    tr.m = omnifw_libm_get(libm);
    if (!tr.m)
        return 0;
    for (int i = 0; i < 3; i++) {
        const piece *pc = find_piece(names[i]);
        if (!pc || pc->curve != (i == 0) || ns[i] != pc->nparams)
            return 0;
        tr.pc[i] = pc;
        for (int j = 0; j < pc->nparams; j++)
            tr.p[i][j] = (float)ps[i][j];     /* F(v) on entry */
    }
    omnifw_traj *out = malloc(sizeof *out);
    if (out)
        *out = tr;
    return out;
}

void omnifw_traj_free(omnifw_traj *tr)
{
    free(tr);
}

void omnifw_traj_at(const omnifw_traj *tr, float t, omnifw_ref *o)
{
    const omnifw_libm *m = tr->m;
    float q[3], h[3], rc[3];
    tr->pc[1]->eval(m, tr->p[1], t, q);         /* ph, dph, ddph */
    tr->pc[2]->eval(m, tr->p[2], t, h);         /* th, dth, ddth */
    tr->pc[0]->eval(m, tr->p[0], q[0], rc);     /* rr, dr_, ddr_ */
    float ph = q[0], dph = q[1], ddph = q[2];
    float rr = rc[0], dr_ = rc[1], ddr_ = rc[2];
    float dr_t = dr_ * dph;
    float ddr_t = ddr_ * dph * dph + dr_ * ddph;
    float c = m->cos(ph), s = m->sin(ph);
    o->Zd[0] = rr, o->Zd[1] = ph, o->Zd[2] = h[0];
    o->dZd[0] = dr_t, o->dZd[1] = dph, o->dZd[2] = h[1];
    o->ddZd[0] = ddr_t, o->ddZd[1] = ddph, o->ddZd[2] = h[2];
    o->pose[0] = rr * c, o->pose[1] = rr * s, o->pose[2] = h[0];
    o->pose_rate[0] = dr_t * c - rr * dph * s;
    o->pose_rate[1] = dr_t * s + rr * dph * c;
    o->pose_rate[2] = h[1];
}
