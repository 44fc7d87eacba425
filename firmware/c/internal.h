/* omnifw internals: the controller object and the pieces the laws share. */
#ifndef OMNIFW_INTERNAL_H
#define OMNIFW_INTERNAL_H

#include <math.h>

#include "omnifw.h"

/* parameter lists: X(ID, "path") entries; an ID becomes an index into
 * omnifw_ctrl.p, the paths are joined into the list omnifw_param_names gives */
#define OMNIFW_INDEX(prefix, id, path) prefix##id,
#define OMNIFW_PATH(id, path) path ";"

/* every controller's first parameters (common.py Controller, PolarMeasure,
 * the kinematics' constants) */
#define COMMON_PARAMS(X) \
    X(DT, "_dt") X(UM, "_um") X(R_EPS, "polar._r_eps") X(PI, "num.pi") \
    X(TWO_PI, "num.two_pi") X(S3, "kin.S3") X(K23, "kin.TWO_THIRDS")
#define COMMON_INDEX(id, path) OMNIFW_INDEX(C_, id, path)
enum { COMMON_PARAMS(COMMON_INDEX) C_N };

#define OMNIFW_MAX_PARAMS 64
#define OMNIFW_MAX_STATE 6

/* a law: the output and the state derivative at the current state */
typedef void (*omnifw_law_fn)(omnifw_ctrl *c, const float ref[5][3], const float meas[3][3],
                              omnifw_out *out, float *sdot);

typedef struct {
    const char *name;
    const char *params;          /* the law's own list (after COMMON_PARAMS) */
    int nparams;
    int nstate;
    /* the index (in the law's list) of the first of the nstate parameters
     * that are the initial state, or -1: it starts at zero */
    int state0;
    omnifw_law_fn law;
} omnifw_law;

struct omnifw_ctrl {
    const omnifw_law *law;
    const omnifw_libm *m;
    float p[OMNIFW_MAX_PARAMS];  /* COMMON_PARAMS, then the law's */
    float state[OMNIFW_MAX_STATE];
    float phi_prev;              /* PolarMeasure.phi_prev */
    int has_phi_prev;
};

extern const omnifw_law omnifw_law_adaptive, omnifw_law_improved, omnifw_law_polar,
    omnifw_law_cartesian;

/* PolarMeasure.measure: Z, Z' from the pose and rate; returns clamped */
int omnifw_polar_measure(omnifw_ctrl *c, const float pose[3], const float rate[3],
                         float phi_ref, float Z[3], float Zdot[3]);

/* common.wheel_pi_law with the gains kp, ki, kff and the anti-windup switch */
void omnifw_wheel_pi(const float v_cmd[3], const float v_meas[3], const float integ[3],
                     float kp, float ki, float kff, int conditional, float um, float U[3],
                     float Ud[3], float idot[3]);

/* kin.wheel_normals_sc: (c0, s0, c1, s1, c2, s2), in the type T */
#define OMNIFW_WHEEL_NORMALS(name, T) \
    static inline void name(T s0, T c0, T S3, T n[6]) \
    { \
        n[0] = c0; \
        n[1] = s0; \
        n[2] = (T)-0.5 * c0 - S3 * s0; \
        n[3] = (T)-0.5 * s0 + S3 * c0; \
        n[4] = (T)-0.5 * c0 + S3 * s0; \
        n[5] = (T)-0.5 * s0 - S3 * c0; \
    }
OMNIFW_WHEEL_NORMALS(omnifw_wheel_normals, float)

/* kin.Gamma: (Gamma_1, Gamma_2) of eq. 5 from cos phi, sin phi, r, r', phi' */
static inline void omnifw_gamma(float c, float s, float r, float rd, float phid, float G[2])
{
    G[0] = -2.0f * rd * phid * s - r * phid * phid * c;
    G[1] = 2.0f * rd * phid * c - r * phid * phid * s;
}

/* the output of an adaptive law: U_demand, U = clip(U_demand), Z, Ze, eta,
 * the estimates (the first three states) and the clamped flag */
void omnifw_adaptive_out(const omnifw_ctrl *c, const float Ud[3], const float Z[3],
                         const float Ze[3], const float eta[3], int clamped, omnifw_out *out);

/* clip to [-um, um] as the laws write it */
static inline float omnifw_clip(float u, float um)
{
    return u > um ? um : (u < -um ? -um : u);
}

/* abs of a float: fabsf clears the sign bit, as numpy's abs of a float32 */
#define omnifw_abs fabsf

extern const float omnifw_nan;

/* numpy's float32 `%` (the floor modulo; common.c) */
float omnifw_remainder(float a, float b);

/* the parameter list of a trajectory piece, or 0 (trajectory.c) */
const char *omnifw_traj_param_names(const char *piece);
/* the odometry's parameter list (odometry.c) */
const char *omnifw_odometry_param_names(void);

#endif
