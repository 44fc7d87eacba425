/* The reference trajectory (firmware/trajectory.py PolarTrajectory.at_scalar
 * and the pieces' eval_scalar), in double precision as the Python evaluates
 * it: a polar curve r(phi) and two time laws phi(t), theta(t). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

/* a piece: (value, first, second derivative) at x from its parameters */
typedef void (*piece_fn)(const double *p, double x, double out[3]);

typedef struct {
    const char *name;      /* the Python class */
    const char *params;    /* its fields, in the order eval takes them */
    int nparams;
    int curve;             /* a curve r(phi) (else a time law) */
    piece_fn eval;
} piece;

static void limacon(const double *p, double phi, double o[3])
{
    double a = p[0], b = p[1];
    double c = cos(phi);
    o[0] = a + b * c;
    o[1] = -b * sin(phi);
    o[2] = -b * c;
}

static void rose(const double *p, double phi, double o[3])
{
    double a = p[0], b = p[1], k = p[2];
    double kp = k * phi;
    double c = cos(kp);
    o[0] = a + b * c;
    o[1] = -b * k * sin(kp);
    o[2] = -b * pow(k, 2.0) * c;       /* k ** 2: libm pow, as in the Python */
}

static void archimedes(const double *p, double phi, double o[3])
{
    o[0] = p[0] * phi + p[1];
    o[1] = p[0];
    o[2] = 0.0;
}

static void linear(const double *p, double t, double o[3])
{
    o[0] = p[0] + p[1] * t;
    o[1] = p[1];
    o[2] = 0.0;
}

/* ConstantRadius (r0) and Constant (q0) */
static void constant(const double *p, double x, double o[3])
{
    (void)x;
    o[0] = p[0];
    o[1] = 0.0;
    o[2] = 0.0;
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
    double p[3][MAX_PIECE_PARAMS];
};

omnifw_traj *omnifw_traj_new(const char *curve, const double *cp, int nc,
                             const char *phi, const double *pp, int np_,
                             const char *theta, const double *tp, int nt)
{
    const char *names[3] = {curve, phi, theta};
    const double *ps[3] = {cp, pp, tp};
    int ns[3] = {nc, np_, nt};
    omnifw_traj tr;
    for (int i = 0; i < 3; i++) {
        const piece *pc = find_piece(names[i]);
        if (!pc || pc->curve != (i == 0) || ns[i] != pc->nparams)
            return 0;
        tr.pc[i] = pc;
        for (int j = 0; j < pc->nparams; j++)
            tr.p[i][j] = ps[i][j];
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

void omnifw_traj_at(const omnifw_traj *tr, double t, omnifw_ref *o)
{
    double q[3], h[3], rc[3];
    tr->pc[1]->eval(tr->p[1], t, q);    /* ph, dph, ddph */
    tr->pc[2]->eval(tr->p[2], t, h);    /* th, dth, ddth */
    tr->pc[0]->eval(tr->p[0], q[0], rc);        /* rr, dr_, ddr_ */
    double ph = q[0], dph = q[1], ddph = q[2];
    double rr = rc[0], dr_ = rc[1], ddr_ = rc[2];
    double dr_t = dr_ * dph;
    double ddr_t = ddr_ * dph * dph + dr_ * ddph;
    double c = cos(ph), s = sin(ph);
    o->Zd[0] = rr, o->Zd[1] = ph, o->Zd[2] = h[0];
    o->dZd[0] = dr_t, o->dZd[1] = dph, o->dZd[2] = h[1];
    o->ddZd[0] = ddr_t, o->ddZd[1] = ddph, o->ddZd[2] = h[2];
    o->pose[0] = rr * c, o->pose[1] = rr * s, o->pose[2] = h[0];
    o->pose_rate[0] = dr_t * c - rr * dph * s;
    o->pose_rate[1] = dr_t * s + rr * dph * c;
    o->pose_rate[2] = h[1];
}
