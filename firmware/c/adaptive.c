/* The paper's adaptive law (firmware/control/adaptive.py, literal_law with
 * float32=True): eq. 13, laws 17-19, e-modification 21-23, the W of ERRATA. */
#include "internal.h"

#define ADAPTIVE_PARAMS(X) \
    X(K11, "gains.k1[0]") X(K12, "gains.k1[1]") X(K13, "gains.k1[2]") \
    X(K21, "gains.k2[0]") X(K22, "gains.k2[1]") X(K23, "gains.k2[2]") \
    X(W1, "gains.boundary_layer[0]") X(W2, "gains.boundary_layer[1]") \
    X(W3, "gains.boundary_layer[2]") \
    X(ALPHA, "model.alpha") X(BETA, "model.beta") X(L, "model.L") \
    X(LM, "gains.lambda_m") X(LJ, "gains.lambda_J") X(LC, "gains.lambda_c") \
    X(EMOD, "gains.emod_tau") X(M0, "gains.m0") X(J0, "gains.J0") X(CH0, "gains.c0")
#define A_INDEX(id, path) OMNIFW_INDEX(A_, id, path)
enum { ADAPTIVE_PARAMS(A_INDEX) A_N };

/* adaptive._sgn: sgn(e) through the boundary layer w */
static float sgn(float e, float w)
{
    if (w > 0.0f) {
        float q = e / w;
        return q > 1.0f ? 1.0f : (q < -1.0f ? -1.0f : q);
    }
    return e > 0.0f ? 1.0f : (e < 0.0f ? -1.0f : 0.0f);
}

static void law(omnifw_ctrl *c, const float ref[5][3], const float meas[3][3],
                omnifw_out *out, float *sdot)
{
    const float *g = c->p + C_N;
    const omnifw_libm *m = c->m;
    const float *Zd = ref[0], *dZd = ref[1], *ddZd = ref[2];
    const float *pose = meas[0], *pose_rate = meas[1];
    float Z[3], Zdot[3];
    int clamped = omnifw_polar_measure(c, pose, pose_rate, Zd[1], Z, Zdot);
    float k11 = g[A_K11], k12 = g[A_K12], k13 = g[A_K13];
    float k21 = g[A_K21], k22 = g[A_K22], k23 = g[A_K23];
    float w1 = g[A_W1], w2 = g[A_W2], w3 = g[A_W3];
    float alpha = g[A_ALPHA], beta = g[A_BETA], L = g[A_L];
    float mh = c->state[0], Jh = c->state[1], ch = c->state[2];
    float r = Z[0], phi = Z[1], th_z = Z[2];
    float rdot = Zdot[0], phidot = Zdot[1], thdot = Zdot[2];
    float ze1 = r - Zd[0], ze2 = phi - Zd[1], ze3 = th_z - Zd[2];
    float e1 = rdot + k11 * ze1 - dZd[0];          /* eta = Z' + K1 Ze - Zd' (eq. 10) */
    float e2 = phidot + k12 * ze2 - dZd[1];
    float e3 = thdot + k13 * ze3 - dZd[2];
    float a1 = ddZd[0], a2 = ddZd[1], a3 = ddZd[2];
    float cp = m->cos(phi), sp = m->sin(phi);
    float G[2];
    omnifw_gamma(cp, sp, r, rdot, phidot, G);
    float G1 = G[0], G2 = G[1];
    /* B q' = beta P^T P q' = beta (1.5 x', 1.5 y', 3 L^2 theta') */
    float Bq1 = beta * (1.5f * pose_rate[0]);
    float Bq2 = beta * (1.5f * pose_rate[1]);
    float Bq3 = beta * (3.0f * L * L * pose_rate[2]);
    float i1 = mh * a1 - (k21 + mh * k11) * e1 - ch * sgn(e1, w1);
    float i2 = mh * a2 - (k22 + mh * k12) * e2 - ch * sgn(e2, w2);
    float i3 = Jh * a3 - (k23 + Jh * k13) * e3 - ch * sgn(e3, w3);
    float p1 = cp * i1 - r * sp * i2, p2 = sp * i1 + r * cp * i2;     /* kin.Phi_apply */
    float F1 = mh * G1 + Bq1 + p1;
    float F2 = mh * G2 + Bq2 + p2;
    float F3 = Bq3 + i3;
    float th = pose[2];
    float n[6];
    omnifw_wheel_normals(m->sin(th), m->cos(th), c->p[C_S3], n);
    float K = c->p[C_K23];
    float w = F3 / (3.0f * L);                      /* kin.P_inv_T_apply */
    float u1 = K * (-n[1] * F1 + n[0] * F2) + w;
    float u2 = K * (-n[3] * F1 + n[2] * F2) + w;
    float u3 = K * (-n[5] * F1 + n[4] * F2) + w;
    u1 = u1 / alpha;
    u2 = u2 / alpha;
    u3 = u3 / alpha;
    float W = e1 * (cp * G1 + sp * G2) + e2 * (-sp * G1 + cp * G2) / r;   /* ERRATA */
    float lm = g[A_LM], lJ = g[A_LJ], lc = g[A_LC];
    float dm = lm * (-(e1 * a1 + e2 * a2) + k11 * (e1 * e1) + k12 * (e2 * e2) - W);
    float dJ = lJ * (-e3 * a3 + k13 * (e3 * e3));
    float dc = lc * (omnifw_abs(e1) + omnifw_abs(e2) + omnifw_abs(e3));
    if (g[A_EMOD] > 0.0f) {
        float tn = g[A_EMOD] * m->sqrt(e1 * e1 + e2 * e2 + e3 * e3);
        dm = dm - lm * tn * mh;
        dJ = dJ - lJ * tn * Jh;
        dc = dc - lc * tn * ch;
    }
    float Ud[3] = {u1, u2, u3}, Ze[3] = {ze1, ze2, ze3}, eta[3] = {e1, e2, e3};
    omnifw_adaptive_out(c, Ud, Z, Ze, eta, clamped, out);
    sdot[0] = dm;
    sdot[1] = dJ;
    sdot[2] = dc;
}

const omnifw_law omnifw_law_adaptive = {
    "adaptive", ADAPTIVE_PARAMS(OMNIFW_PATH), A_N, 3, A_M0, law,   /* m_hat, J_hat, c_hat */
};
