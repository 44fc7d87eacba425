/* omnifw: the control code of the robot's firmware in C (C99), single precision
 * as a Nios II/f with its floating-point hardware (FPH2) runs it.
 *
 * The laws are the line-by-line translation of firmware/control/ (adaptive.py,
 * improved.py, baselines.py, common.py) with float32=True: every input is
 * rounded to float on entry, every operation is one IEEE single operation in
 * the Python's order (compile with -ffp-contract=off, no fast-math), libm
 * calls go through an omnifw_libm table, chosen by name: "target" (sinf,
 * cosf, atan2f, tanhf, sqrtf, the single-precision functions the Nios II's
 * libm gives; on the host, its own) or "host" (the double function of the
 * float argument rounded to float, tanhf but for that: what the Python
 * float32 build computes, common.c).
 *
 * The reference trajectory and the odometry are translated from
 * firmware/trajectory.py and firmware/odometry.py, in single precision too
 * (their float32 paths: PolarTrajectory.at_float32, Odometry with
 * float32=True), the count deltas as 32-bit integers. The sines and cosines
 * take their argument back to [-pi, pi) first (the phase wrap, common.c).
 *
 * No gain or constant is typed here: each object takes its parameters at
 * creation as an array of doubles (rounded to float on entry), in the order of its parameter list
 * (omnifw_param_names), each entry of which names where the Python finds the
 * value (firmware/c/__init__.py resolves them). */
#ifndef OMNIFW_H
#define OMNIFW_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    float (*sin)(float);
    float (*cos)(float);
    float (*atan2)(float, float);
    float (*tanh)(float);
    float (*sqrt)(float);
} omnifw_libm;

/* a libm mode's table ("target", "host", or "checked": the target's results,
 * each call compared with the host's in omnifw_libm_stats), or 0 */
const omnifw_libm *omnifw_libm_get(const char *mode);

/* the "checked" calls so far: out = {calls, calls whose results differ, the
 * largest difference in ulp}; then zeroed if reset */
void omnifw_libm_stats(long out[3], int reset);

/* a libm function by name ("sin", "cos", "tanh", "sqrt": one argument;
 * "atan2": two, y then x) in a mode; NaN for an unknown name or mode (the
 * tests compare the two modes through it) */
float omnifw_libm_call(const char *mode, const char *name, float a, float b);

/* the SHA-256 prefix of the sources and flags the library was built from */
const char *omnifw_source_hash(void);

/* what the controller is given (the odometry's floats) */
typedef struct {
    float pose[3], pose_rate[3], wheel_speed[3];
} omnifw_meas;

/* the reference at one time: Zd, dZd, ddZd, pose, pose_rate (trajectory.py) */
typedef struct {
    float Zd[3], dZd[3], ddZd[3], pose[3], pose_rate[3];
} omnifw_ref;

/* one controller update (common.py ControlOutput + Diagnostics); fields a
 * law does not have are NaN */
typedef struct {
    float U[3], U_demand[3];
    float est[3], Z[3], Zd[3], Ze[3], eta[3], ref_pose[3], v_cmd[3];
    int clamped;
} omnifw_out;

typedef struct omnifw_ctrl omnifw_ctrl;

/* the parameter list of a controller ("adaptive", "improved", "polar",
 * "cartesian"), a trajectory piece (the Python class names: "Limacon", "Rose",
 * "Archimedes", "ConstantRadius", "Linear", "Constant") or "odometry", as
 * ';'-separated paths; 0 for an unknown name */
const char *omnifw_param_names(const char *name);
/* the controller names, ';'-separated */
const char *omnifw_controllers(void);

/* a controller, its parameters in the order of omnifw_param_names(law);
 * 0 if the law is unknown, n is not the list's length or the libm mode is
 * unknown */
omnifw_ctrl *omnifw_ctrl_new(const char *law, const double *params, int n, const char *libm);
void omnifw_ctrl_free(omnifw_ctrl *c);
/* back to the initial state (estimates, integrators, the unwrapped phi) */
void omnifw_ctrl_reset(omnifw_ctrl *c);
/* the law at the current state, then forward Euler state += dt * state' */
void omnifw_ctrl_update(omnifw_ctrl *c, const omnifw_ref *ref, const omnifw_meas *m,
                        omnifw_out *out);
/* the state (up to 6 values, as doubles); returns how many */
int omnifw_ctrl_state(const omnifw_ctrl *c, double *out);
/* set the state (rounded to float); returns 0, or -1 if n is wrong */
int omnifw_ctrl_set_state(omnifw_ctrl *c, const double *s, int n);

/* the reference trajectory: a polar curve and two time laws (trajectory.py) */
typedef struct omnifw_traj omnifw_traj;
/* the pieces by class name with their parameters (omnifw_param_names of each,
 * rounded to float) and a libm mode; 0 for an unknown piece, a wrong count or
 * an unknown mode */
omnifw_traj *omnifw_traj_new(const char *curve, const double *cp, int nc,
                             const char *phi, const double *pp, int np_,
                             const char *theta, const double *tp, int nt, const char *libm);
void omnifw_traj_free(omnifw_traj *tr);
/* PolarTrajectory.at_float32(t) */
void omnifw_traj_at(const omnifw_traj *tr, float t, omnifw_ref *out);

/* Odometry._advance_float32: the pose moved by the counts now since old;
 * params in the order of omnifw_param_names("odometry"), as floats; delta
 * gets the signed count deltas modulo 2^32 */
void omnifw_odometry_update(const omnifw_libm *m, const float *params, float pose[3],
                            const unsigned old[3], const unsigned now[3], int delta[3]);
/* VelocityEstimator.update, method "delta", in place on V */
void omnifw_velocity_delta(float k, float a, int filtered, const int dn[3], float V[3]);
/* kinematics.pose_rate_from_wheels: q' = P^-1(theta) V, with kin.S3, kin.TWO_THIRDS */
void omnifw_pose_rate(const omnifw_libm *m, float theta, const float V[3], float L, float S3,
                      float K, float out[3]);

/* one control job's law: the reference at t, then the controller update */
void omnifw_control_step(omnifw_ctrl *c, const omnifw_traj *tr, float t,
                         const omnifw_meas *m, omnifw_out *out);

#ifdef __cplusplus
}
#endif
#endif
