/* Dead reckoning and wheel speeds from the QEP counts (firmware/odometry.py
 * Odometry._advance_float32, VelocityEstimator.update's "delta" method, and
 * kinematics.pose_rate_from_wheels), in single precision: the count deltas
 * are 32-bit integers (modulo 2^32, signed), everything after them floats. */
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

void omnifw_odometry_update(const omnifw_libm *m, const float *p, float pose[3],
                            const unsigned old[3], const unsigned now[3], int delta[3])
{
    for (int i = 0; i < 3; i++)    /* modulo 2^32, as a signed 32-bit value (_wrap_delta) */
        delta[i] = (int)(now[i] - old[i]);
    float k = p[O_M_PER_COUNT], L = p[O_L], S3 = p[O_S3], K = p[O_K23];
    float s1 = k * (float)delta[0], s2 = k * (float)delta[1], s3 = k * (float)delta[2];
    float dth = (s1 + s2 + s3) / (3.0f * L);
    float n[6];
    if (p[O_MIDPOINT] != 0.0f) {
        float th = pose[2] + 0.5f * dth;
        omnifw_wheel_normals(m->sin(th), m->cos(th), S3, n);
        pose[0] += K * (-n[1] * s1 - n[3] * s2 - n[5] * s3);
        pose[1] += K * (n[0] * s1 + n[2] * s2 + n[4] * s3);
        pose[2] += dth;
        return;
    }
    float th = pose[2], scale = 1.0f;
    if (p[O_ARC] != 0.0f) {
        th = pose[2] + 0.5f * dth;
        if (dth != 0.0f) {
            float h = 0.5f * dth;
            scale = m->sin(h) / h;
        }
    }
    omnifw_wheel_normals(m->sin(th), m->cos(th), S3, n);      /* kin.pose_rate_from_wheels_n */
    float dx = K * (-n[1] * s1 - n[3] * s2 - n[5] * s3);
    float dy = K * (n[0] * s1 + n[2] * s2 + n[4] * s3);
    pose[0] += scale * dx;
    pose[1] += scale * dy;
    pose[2] += dth;
}

/* VelocityEstimator.update, method "delta": V_i = k dn_i (k = m_per_count / dt),
 * through the low-pass y += a (x - y) when filtered */
void omnifw_velocity_delta(float k, float a, int filtered, const int dn[3], float V[3])
{
    for (int i = 0; i < 3; i++) {
        float x = k * (float)dn[i];
        V[i] = filtered ? V[i] + a * (x - V[i]) : x;
    }
}

void omnifw_pose_rate(const omnifw_libm *m, float theta, const float V[3], float L, float S3,
                      float K, float out[3])
{
    float n[6];
    omnifw_wheel_normals(m->sin(theta), m->cos(theta), S3, n);
    out[0] = K * (-n[1] * V[0] - n[3] * V[1] - n[5] * V[2]);
    out[1] = K * (n[0] * V[0] + n[2] * V[1] + n[4] * V[2]);
    out[2] = (V[0] + V[1] + V[2]) / (3.0f * L);
}
