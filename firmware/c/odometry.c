/* Dead reckoning and wheel speeds from the QEP counts (firmware/odometry.py
 * Odometry.update, VelocityEstimator.update's "delta" method, and
 * kinematics.pose_rate_from_wheels), in double precision as the Python. */
#include <math.h>

#include "internal.h"

#define ODOMETRY_PARAMS(X) \
    X(M_PER_COUNT, "_m_per_count") X(L, "_L") X(S3, "kin.S3") X(K23, "kin.TWO_THIRDS") \
    X(MIDPOINT, "integration==midpoint") X(ARC, "integration==arc")
#define O_INDEX(id, path) OMNIFW_INDEX(O_, id, path)
enum { ODOMETRY_PARAMS(O_INDEX) O_N };

const char *omnifw_odometry_param_names(void)
{
    return ODOMETRY_PARAMS(OMNIFW_PATH);
}

/* the count delta modulo 2^32, signed (odometry._wrap_delta) */
static long long wrap_delta(long long now, long long old)
{
    unsigned long long d = (unsigned long long)(now - old) & 0xFFFFFFFFull;
    return d & 0x80000000ull ? (long long)d - (1LL << 32) : (long long)d;
}

void omnifw_odometry_update(const double *p, double pose[3], const long long old[3],
                            const long long now[3], long long delta[3])
{
    for (int i = 0; i < 3; i++)
        delta[i] = wrap_delta(now[i], old[i]);
    double k = p[O_M_PER_COUNT], L = p[O_L], S3 = p[O_S3], K = p[O_K23];
    double s1 = k * (double)delta[0], s2 = k * (double)delta[1], s3 = k * (double)delta[2];
    double dth = (s1 + s2 + s3) / (3.0 * L);
    double n[6];
    if (p[O_MIDPOINT] != 0.0) {
        double th = pose[2] + 0.5 * dth;
        omnifw_wheel_normals_d(sin(th), cos(th), S3, n);
        pose[0] += K * (-n[1] * s1 - n[3] * s2 - n[5] * s3);
        pose[1] += K * (n[0] * s1 + n[2] * s2 + n[4] * s3);
        pose[2] += dth;
        return;
    }
    double th = pose[2], scale = 1.0;
    if (p[O_ARC] != 0.0) {
        th = pose[2] + 0.5 * dth;
        if (dth != 0.0) {
            double h = 0.5 * dth;
            scale = sin(h) / h;
        }
    }
    omnifw_wheel_normals_d(sin(th), cos(th), S3, n);          /* kin.pose_rate_from_wheels_n */
    double dx = K * (-n[1] * s1 - n[3] * s2 - n[5] * s3);
    double dy = K * (n[0] * s1 + n[2] * s2 + n[4] * s3);
    pose[0] += scale * dx;
    pose[1] += scale * dy;
    pose[2] += dth;
}

/* VelocityEstimator.update, method "delta": V_i = k dn_i (k = m_per_count / dt),
 * through the low-pass y += a (x - y) when filtered */
void omnifw_velocity_delta(double k, double a, int filtered, const long long dn[3],
                           double V[3])
{
    for (int i = 0; i < 3; i++) {
        double x = k * (double)dn[i];
        V[i] = filtered ? V[i] + a * (x - V[i]) : x;
    }
}

void omnifw_pose_rate(double theta, const double V[3], double L, double S3, double K,
                      double out[3])
{
    double n[6];
    omnifw_wheel_normals_d(sin(theta), cos(theta), S3, n);
    out[0] = K * (-n[1] * V[0] - n[3] * V[1] - n[5] * V[2]);
    out[1] = K * (n[0] * V[0] + n[2] * V[1] + n[4] * V[2]);
    out[2] = (V[0] + V[1] + V[2]) / (3.0 * L);
}
