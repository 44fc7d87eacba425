/* The redesigned adaptive law (firmware/control/improved.py,
 * ImprovedAdaptiveController.law with float32=True). Its constants are the
 * ones the Python controller computed at construction, in single precision
 * (_k, _geo, _rates, _nominal, _lim and the bounds); the switches are the
 * gains' booleans. */
#include "internal.h"

#define IMPROVED_PARAMS(X) \
    X(K11, "_k[0]") X(K12, "_k[1]") X(K13, "_k[2]") \
    X(K21, "_k[3]") X(K22, "_k[4]") X(K23, "_k[5]") \
    X(L, "_geo[0]") X(ALPHA, "_geo[1]") X(BETA, "_geo[2]") X(B1, "_geo[3]") X(B3, "_geo[4]") \
    X(LM, "_rates[0]") X(LJ, "_rates[1]") X(LC, "_rates[2]") X(LF, "_rates[3]") \
    X(M_N, "_nominal[0]") X(J_N, "_nominal[1]") \
    X(VS, "_lim[0]") X(V_PULL, "_lim[1]") X(HEADROOM, "_lim[2]") X(EPS, "_lim[3]") \
    X(ADAPT_RADIUS, "_lim[4]") X(U_FLOOR, "_lim[5]") X(BETA15, "_lim[6]") \
    X(BL_RAD, "_lim[7]") \
    X(MLO, "_mb[0]") X(MHI, "_mb[1]") X(JLO, "_Jb[0]") X(JHI, "_Jb[1]") \
    X(CLO, "_cb[0]") X(CHI, "_cb[1]") X(FLO, "_fb[0]") X(FHI, "_fb[1]") \
    X(DCAL, "gains.dcal") X(KEEP_DAMPING, "gains.keep_damping") \
    X(FRICTION, "gains.friction") X(PHYSICAL_ROBUST, "gains.physical_robust") \
    X(PROJECTION, "gains.projection") X(ANTI_WINDUP, "gains.anti_windup") \
    X(GOVERNOR, "gains.governor") X(TRANSIENT_FREEZE, "gains.transient_freeze") \
    X(M0, "gains.m0") X(J0, "gains.J0") X(CH0, "gains.c0") X(FW0, "gains.fw0") \
    X(FT0, "gains.ft0")
#define I_INDEX(id, path) OMNIFW_INDEX(I_, id, path)
enum { IMPROVED_PARAMS(I_INDEX) I_N };

static float sat1(float q)
{
    return q > 1.0f ? 1.0f : (q < -1.0f ? -1.0f : q);
}

/* est + dt est' kept in [lo, hi]: the derivative that lands there */
static float project(float est, float d, float dt, float lo, float hi)
{
    float x = est + dt * d;
    return ((x > hi ? hi : (x < lo ? lo : x)) - est) / dt;
}

static void law(omnifw_ctrl *c, const float ref[5][3], const float meas[3][3],
                omnifw_out *out, float *sdot)
{
    const float *g = c->p + C_N;
    const omnifw_libm *m = c->m;
    const float *Zd = ref[0], *dZd = ref[1], *ddZd = ref[2], *rrate = ref[4];
    const float *pose = meas[0], *rate = meas[1];
    float k11 = g[I_K11], k12 = g[I_K12], k13 = g[I_K13];
    float k21 = g[I_K21], k22 = g[I_K22], k23 = g[I_K23];
    float L = g[I_L], alpha = g[I_ALPHA], B1 = g[I_B1], B3 = g[I_B3];
    float vs = g[I_VS], eps = g[I_EPS], adapt_radius = g[I_ADAPT_RADIUS];
    float um = c->p[C_UM], S3 = c->p[C_S3], K = c->p[C_K23];
    int friction = g[I_FRICTION] != 0.0f, governor = g[I_GOVERNOR] != 0.0f;
    int physical = g[I_PHYSICAL_ROBUST] != 0.0f;
    float Z[3], Zdot[3];
    int clamped = omnifw_polar_measure(c, pose, rate, Zd[1], Z, Zdot);
    float mh = c->state[0], Jh = c->state[1], ch = c->state[2];
    float fwh = c->state[3], fth = c->state[4];
    float r = Z[0], phi = Z[1], th = Z[2];
    float rdot = Zdot[0], phidot = Zdot[1], thdot = Zdot[2];
    float cp = m->cos(phi), sp = m->sin(phi);
    float Ze[3] = {r - Zd[0], phi - Zd[1], th - Zd[2]};
    /* w = K1 Ze: pull-in, polar units */
    float w1 = k11 * Ze[0], w2 = k12 * Ze[1], w3 = k13 * Ze[2];
    float s0 = m->sin(th), c0 = m->cos(th);        /* kin.wheel_normals_sc */
    float c1 = -0.5f * c0 - S3 * s0;
    float s1_ = -0.5f * s0 + S3 * c0;
    float c2 = -0.5f * c0 + S3 * s0;
    float s2_ = -0.5f * s0 - S3 * c0;
    /* --- feed-forward along the reference */
    float rd = Zd[0], phid = Zd[1];
    float rdd1 = dZd[0], phid1 = dZd[1];
    float cd = m->cos(phid), sd = m->sin(phid);
    float a_rad = ddZd[0] - rd * phid1 * phid1;
    float a_tan = rd * ddZd[1] + 2.0f * rdd1 * phid1;
    float ad1 = a_rad * cd - a_tan * sd, ad2 = a_rad * sd + a_tan * cd, ad3 = ddZd[2];
    float qx = rrate[0], qy = rrate[1], qt = rrate[2];
    float V1 = -s0 * qx + c0 * qy + L * qt;        /* V_d = P q_d' */
    float V2 = -s1_ * qx + c1 * qy + L * qt;
    float V3 = -s2_ * qx + c2 * qy + L * qt;
    float f1 = m->tanh(V1 / vs), f2 = m->tanh(V2 / vs), f3 = m->tanh(V3 / vs);
    float Yw1 = -s0 * f1 - s1_ * f2 - s2_ * f3;    /* kin.PT_apply */
    float Yw2 = c0 * f1 + c1 * f2 + c2 * f3;
    float Yw3 = L * (f1 + f2 + f3);
    float t1 = c0 * qx + s0 * qy;                  /* kin.normal_speeds */
    float t2 = c1 * qx + s1_ * qy;
    float t3 = c2 * qx + s2_ * qy;
    float a1 = m->tanh(t1 / vs), a2 = m->tanh(t2 / vs), a3 = m->tanh(t3 / vs);
    float Yt1 = a1 * c0 + a2 * c1 + a3 * c2;       /* kin.normals_combine */
    float Yt2 = a1 * s0 + a2 * s1_ + a3 * s2_;
    float Ff1 = mh * ad1 + B1 * qx;
    float Ff2 = mh * ad2 + B1 * qy;
    float Ff3 = Jh * ad3 + B3 * qt;
    if (friction) {
        Ff1 = Ff1 + fwh * Yw1 + fth * Yt1;
        Ff2 = Ff2 + fwh * Yw2 + fth * Yt2;
        Ff3 = Ff3 + fwh * Yw3;
    }
    /* --- governor: the pull-in speed limited to the voltage budget */
    float kap1 = 1.0f, kap2 = 1.0f, kap3 = 1.0f;
    if (governor) {
        float w = Ff3 / (3.0f * L);                /* kin.P_inv_T_apply */
        float p1 = K * (-s0 * Ff1 + c0 * Ff2) + w;
        float p2 = K * (-s1_ * Ff1 + c1 * Ff2) + w;
        float p3 = K * (-s2_ * Ff1 + c2 * Ff2) + w;
        float u_ff = omnifw_abs(p1);               /* max(|p1|, |p2|, |p3|) */
        if (omnifw_abs(p2) > u_ff)
            u_ff = omnifw_abs(p2);
        if (omnifw_abs(p3) > u_ff)
            u_ff = omnifw_abs(p3);
        u_ff = u_ff / alpha;
        float room = um - u_ff;                    /* max(um - u_ff, u_floor) */
        if (g[I_U_FLOOR] > room)
            room = g[I_U_FLOOR];
        float vlim = g[I_V_PULL];                  /* min(v_pull, ...) */
        float v2 = g[I_HEADROOM] * room * alpha / g[I_BETA15];
        if (v2 < vlim)
            vlim = v2;
        float wp2 = r * w2, wp3 = L * w3;
        float nxy = m->sqrt(w1 * w1 + wp2 * wp2);
        if (nxy > vlim)
            kap1 = kap2 = vlim / nxy;
        if (omnifw_abs(wp3) > vlim)
            kap3 = vlim / omnifw_abs(wp3);
    }
    float Zr1 = dZd[0] - kap1 * w1, Zr2 = dZd[1] - kap2 * w2, Zr3 = dZd[2] - kap3 * w3;
    float e1 = rdot - Zr1, e2 = phidot - Zr2, e3 = thdot - Zr3;    /* eta = Z' - Z'_r */
    float s1 = e1, s2 = r * e2, s3 = L * e3;       /* radial, tangential, rim (m/s) */
    /* --- mass terms */
    float G[2];
    omnifw_gamma(cp, sp, r, rdot, phidot, G);
    float G1 = G[0], G2 = G[1];
    float i1 = ddZd[0] - kap1 * k11 * e1;
    float i2 = ddZd[1] - kap2 * k12 * e2;
    float i3 = ddZd[2] - kap3 * k13 * e3;
    float as1 = cp * i1 - r * sp * i2, as2 = sp * i1 + r * cp * i2;    /* kin.Phi_apply */
    as1 = as1 + G1;
    as2 = as2 + G2;
    float as3 = i3;
    float Fm1, Fm2, Fm3, reg1, reg2, reg3;
    if (g[I_DCAL] != 0.0f) {
        float m_n = g[I_M_N], J_n = g[I_J_N];
        Fm1 = mh * ad1 + m_n * (as1 - ad1);
        Fm2 = mh * ad2 + m_n * (as2 - ad2);
        Fm3 = Jh * ad3 + J_n * (as3 - ad3);
        reg1 = ad1, reg2 = ad2, reg3 = ad3;
    } else {
        Fm1 = mh * as1, Fm2 = mh * as2, Fm3 = Jh * as3;
        reg1 = as1, reg2 = as2, reg3 = as3;
    }
    /* --- damping */
    float Fb1, Fb2, Fb3;
    if (g[I_KEEP_DAMPING] != 0.0f) {
        float qr1 = cp * Zr1 - r * sp * Zr2, qr2 = sp * Zr1 + r * cp * Zr2;
        Fb1 = B1 * qr1, Fb2 = B1 * qr2, Fb3 = B3 * Zr3;
    } else {
        Fb1 = B1 * rate[0], Fb2 = B1 * rate[1], Fb3 = B3 * rate[2];
    }
    /* --- feedback and robust term in the polar frame */
    float q1, q2, q3;
    if (physical) {
        q1 = s1 / eps, q2 = s2 / eps, q3 = s3 / eps;
    } else {
        float bl = g[I_BL_RAD];
        q1 = e1 / bl, q2 = e2 / bl, q3 = e3 / bl;
    }
    q1 = sat1(q1);
    q2 = sat1(q2);
    q3 = sat1(q3);
    float rb1, rb2, rb3;
    if (physical) {
        rb1 = ch * q1, rb2 = ch * q2, rb3 = ch * (L * q3);
    } else {
        rb1 = ch * q1, rb2 = ch * (r * q2), rb3 = ch * q3;
    }
    float fb1 = k21 * e1 + rb1;
    float fb2 = k22 * r * e2 + rb2;
    float fb3 = k23 * e3 + rb3;
    float Fx = Fm1 + Fb1 + -(cp * fb1 - sp * fb2);
    float Fy = Fm2 + Fb2 + -(sp * fb1 + cp * fb2);
    float Ft = Fm3 + Fb3 + -fb3;
    if (friction) {
        Fx = Fx + fwh * Yw1 + fth * Yt1;
        Fy = Fy + fwh * Yw2 + fth * Yt2;
        Ft = Ft + fwh * Yw3;
    }
    float w = Ft / (3.0f * L);                     /* U = (P^T)^-1 F / alpha */
    float u1 = (K * (-s0 * Fx + c0 * Fy) + w) / alpha;
    float u2 = (K * (-s1_ * Fx + c1 * Fy) + w) / alpha;
    float u3 = (K * (-s2_ * Fx + c2 * Fy) + w) / alpha;
    /* --- adaptation */
    float lm = g[I_LM], lJ = g[I_LJ], lc = g[I_LC], lf = g[I_LF];
    float sc1 = cp * s1 - sp * s2, sc2 = sp * s1 + cp * s2, sc3 = e3;   /* s = Phi eta */
    float dm = -lm * (sc1 * reg1 + sc2 * reg2);
    float dJ = -lJ * sc3 * reg3;
    float dc, dfw, dft;
    if (physical) {                                /* dead zone inside the layer */
        float d1 = omnifw_abs(s1) - eps, d2 = omnifw_abs(s2) - eps, d3 = omnifw_abs(s3) - eps;
        dc = lc * ((d1 > 0.0f ? d1 : 0.0f) + (d2 > 0.0f ? d2 : 0.0f) + (d3 > 0.0f ? d3 : 0.0f));
    } else {
        dc = lc * (omnifw_abs(e1) + omnifw_abs(e2) + omnifw_abs(e3));
    }
    if (friction) {
        dfw = -lf * (sc1 * Yw1 + sc2 * Yw2 + sc3 * Yw3);
        dft = -lf * (sc1 * Yt1 + sc2 * Yt2);
    } else {
        dfw = dft = 0.0f;
    }
    if (g[I_ANTI_WINDUP] != 0.0f &&
        (omnifw_abs(u1) > um || omnifw_abs(u2) > um || omnifw_abs(u3) > um))
        dm = dJ = dc = dfw = dft = 0.0f;
    if (g[I_TRANSIENT_FREEZE] != 0.0f) {
        float rz = r * Ze[1];
        if ((governor && (kap1 < 1.0f || kap3 < 1.0f)) ||
            m->sqrt(Ze[0] * Ze[0] + rz * rz) > adapt_radius ||
            omnifw_abs(L * Ze[2]) > adapt_radius)
            dm = dJ = 0.0f;
    }
    if (g[I_PROJECTION] != 0.0f) {
        float dt = c->p[C_DT];
        dm = project(mh, dm, dt, g[I_MLO], g[I_MHI]);
        dJ = project(Jh, dJ, dt, g[I_JLO], g[I_JHI]);
        dc = project(ch, dc, dt, g[I_CLO], g[I_CHI]);
        dfw = project(fwh, dfw, dt, g[I_FLO], g[I_FHI]);
        dft = project(fth, dft, dt, g[I_FLO], g[I_FHI]);
    }
    float Ud[3] = {u1, u2, u3}, eta[3] = {e1, e2, e3};
    omnifw_adaptive_out(c, Ud, Z, Ze, eta, clamped, out);
    sdot[0] = dm;
    sdot[1] = dJ;
    sdot[2] = dc;
    sdot[3] = dfw;
    sdot[4] = dft;
}

const omnifw_law omnifw_law_improved = {
    "improved", IMPROVED_PARAMS(OMNIFW_PATH), I_N, 5, I_M0, law,   /* m0 .. ft0 */
};
