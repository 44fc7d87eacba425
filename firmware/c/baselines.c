/* The paper's two comparison controllers (firmware/control/baselines.py with
 * float32=True): the polar kinematic law of ref. [14] and the Cartesian PI of
 * ref. [7], both through the per-wheel PI loop (common.wheel_pi_law). */
#include "internal.h"

#define WHEEL_PI_PARAMS(X) \
    X(KP, "wheel_pi.kp") X(KI, "wheel_pi.ki") X(KFF, "wheel_pi.kff") \
    X(COND, "wheel_pi.anti_windup==conditional")

#define POLAR_PARAMS(X) X(K1, "_k[0]") X(K2, "_k[1]") X(K3, "_k[2]") X(L, "_L") \
    WHEEL_PI_PARAMS(X)
#define P_INDEX(id, path) OMNIFW_INDEX(P_, id, path)
enum { POLAR_PARAMS(P_INDEX) P_N };

#define CARTESIAN_PARAMS(X) \
    X(KP1, "_kp[0]") X(KP2, "_kp[1]") X(KP3, "_kp[2]") \
    X(KI1, "_ki[0]") X(KI2, "_ki[1]") X(KI3, "_ki[2]") X(L, "_L") WHEEL_PI_PARAMS(X)
#define X_INDEX(id, path) OMNIFW_INDEX(X_, id, path)
enum { CARTESIAN_PARAMS(X_INDEX) X_N };

/* kin.rim_speeds_n: V_i = -s_i x' + c_i y' + L theta' */
static void rim_speeds(const float n[6], float L, float xd, float yd, float thd, float V[3])
{
    V[0] = -n[1] * xd + n[0] * yd + L * thd;
    V[1] = -n[3] * xd + n[2] * yd + L * thd;
    V[2] = -n[5] * xd + n[4] * yd + L * thd;
}

static void polar_law(omnifw_ctrl *c, const float ref[5][3], const float meas[3][3],
                      omnifw_out *out, float *sdot)
{
    const float *g = c->p + C_N;
    const omnifw_libm *m = c->m;
    const float *Zd = ref[0], *dZd = ref[1];
    float Z[3], Zdot[3];
    int clamped = omnifw_polar_measure(c, meas[0], meas[1], Zd[1], Z, Zdot);
    float r = Z[0], phi = Z[1], th = Z[2];
    float Ze[3] = {r - Zd[0], phi - Zd[1], th - Zd[2]};
    /* Z'_cmd = Zd' - K Ze; V_cmd = P(theta) Phi(r, phi) Z'_cmd */
    float z1 = dZd[0] - g[P_K1] * Ze[0], z2 = dZd[1] - g[P_K2] * Ze[1];
    float z3 = dZd[2] - g[P_K3] * Ze[2];
    float cp = m->cos(phi), sp = m->sin(phi);
    float qx = cp * z1 - r * sp * z2, qy = sp * z1 + r * cp * z2;    /* kin.Phi_apply */
    float n[6], v_cmd[3], Ud[3];
    omnifw_wheel_normals(m->sin(th), m->cos(th), c->p[C_S3], n);
    rim_speeds(n, g[P_L], qx, qy, z3, v_cmd);
    omnifw_wheel_pi(v_cmd, meas[2], c->state, g[P_KP], g[P_KI], g[P_KFF], g[P_COND] != 0.0f,
                    c->p[C_UM], out->U, Ud, sdot);
    for (int i = 0; i < 3; i++) {
        out->U_demand[i] = Ud[i];
        out->Z[i] = Z[i];
        out->Ze[i] = Ze[i];
        out->v_cmd[i] = v_cmd[i];
    }
    out->clamped = clamped;
}

static void cartesian_law(omnifw_ctrl *c, const float ref[5][3], const float meas[3][3],
                          omnifw_out *out, float *sdot)
{
    const float *g = c->p + C_N;
    const omnifw_libm *m = c->m;
    const float *Zd = ref[0], *rpose = ref[3], *rrate = ref[4];
    const float *pose = meas[0];
    const float *st = c->state;
    const float kp[3] = {g[X_KP1], g[X_KP2], g[X_KP3]}, ki[3] = {g[X_KI1], g[X_KI2], g[X_KI3]};
    float e[3], qc[3];
    for (int i = 0; i < 3; i++)
        e[i] = rpose[i] - pose[i];
    /* q'_cmd = qd' + Kp e + Ki int e; V_cmd = P(theta) q'_cmd */
    for (int i = 0; i < 3; i++)
        qc[i] = rrate[i] + kp[i] * e[i] + ki[i] * st[i];
    float n[6], v_cmd[3], Ud[3];
    omnifw_wheel_normals(m->sin(pose[2]), m->cos(pose[2]), c->p[C_S3], n);
    rim_speeds(n, g[X_L], qc[0], qc[1], qc[2], v_cmd);
    float um = c->p[C_UM];
    omnifw_wheel_pi(v_cmd, meas[2], st + 3, g[X_KP], g[X_KI], g[X_KFF], g[X_COND] != 0.0f,
                    um, out->U, Ud, sdot + 3);
    int rail = omnifw_abs(Ud[0]) > um || omnifw_abs(Ud[1]) > um || omnifw_abs(Ud[2]) > um;
    for (int i = 0; i < 3; i++)         /* outer anti-windup: any wheel on the rail */
        sdot[i] = rail ? 0.0f : e[i];
    float Z[3], Zdot[3];                /* the polar state for the diagnostics only */
    out->clamped = omnifw_polar_measure(c, pose, meas[1], Zd[1], Z, Zdot);
    for (int i = 0; i < 3; i++) {
        out->U_demand[i] = Ud[i];
        out->Z[i] = Z[i];
        out->Ze[i] = Z[i] - Zd[i];
        out->v_cmd[i] = v_cmd[i];
    }
}

const omnifw_law omnifw_law_polar = {
    "polar", POLAR_PARAMS(OMNIFW_PATH), P_N, 3, -1, polar_law,
};

const omnifw_law omnifw_law_cartesian = {
    "cartesian", CARTESIAN_PARAMS(OMNIFW_PATH), X_N, 6, -1, cartesian_law,
};
