// One 50 Hz control tick of N MuJoCo Go2 robots in C: the compiled form of
// Go2MujocoBackend.step + readings (go2_mujoco.py), for go2_tick.py (ctypes).
//
// Per robot, the same steps as the Python path, in the same order:
//   heading hold wz = clip(gain * wrap(yaw_ref - yaw), +-limit)      (TaskConfig.yaw_hold)
//   command slew limit and clip, velocity trim with anti-windup       (write_policy_observation)
//   pi_ll's observation (45, float64 arithmetic rounded to float32, clipped to +-100)
//   pi_ll: Gemm/Elu chain in float32 (WalkingPolicy), output clipped to +-100
//   joint targets q_default + action * scale into the position actuators  (apply_action)
//   mj_step x substeps, BADQACC divergence, contact sensors            (advance)
//   position, collided, fallen                                         (readings)
// The arithmetic is that of the Python path except pi_ll's float32 sums (another summation
// order than ONNX Runtime's, and a polynomial exp in the ELU): actions agree to float32
// rounding (tests/test_go2_tick.py).

#include <math.h>
#include <mujoco/mujoco.h>
#include <string.h>

#define NJ 12
#define OBS 45
#define MAX_LAYERS 8
#define MAX_WIDTH 1024
#define MAX_SENSORS 32
#define OB 32

typedef struct {
  int n_layers;
  int dims[MAX_LAYERS + 1];          // dims[0] inputs ... dims[n_layers] outputs
  const float* weights_t[MAX_LAYERS];  // layer l: (dims[l], dims[l+1]) row-major (W transposed)
  const float* biases[MAX_LAYERS];
} go2_policy;

typedef struct {  // one robot: its configuration, then its controller state
  int substeps, bq, bv, trunk, track_velocity, use_window, n_obstacle_sensors, floor_sensor;
  int qadr[NJ], dadr[NJ], act[NJ];
  int obstacle_sensors[MAX_SENSORS];
  double default_pose[NJ], action_scale[NJ];
  double vmax[3], slew[3], trim_limit[3], trim_window[3], ki_dt[3];
  double trim_alpha, trim_outside_gain, ang_vel_scale, joint_vel_scale;
  double yaw_gain, yaw_rate_limit, fall_height, min_up;  // min_up: cos(max_tilt), or -2: none
  // state (Go2Sim._command, _measured, _trim, _last_action, yaw_ref, flags)
  double command[3], measured[3], trim[3], last_action[NJ], yaw_ref;
  int diverged, collided, floor_contact;
} go2_robot;

static inline double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

// e^x for x <= 0 (float32): 2^n p(r), |r| <= ln2 / 2, p the degree-7 Taylor polynomial.
static inline float exp_nonpositive(float x) {
  if (x < -87.0f) x = -87.0f;
  const float n = nearbyintf(x * 1.44269504088896341f);
  const float r = x - n * 0.693145751953125f - n * 1.42860682030941723212e-6f;
  float p = 1.0f / 5040.0f;
  p = p * r + 1.0f / 720.0f;
  p = p * r + 1.0f / 120.0f;
  p = p * r + 1.0f / 24.0f;
  p = p * r + 1.0f / 6.0f;
  p = p * r + 0.5f;
  p = p * r + 1.0f;
  p = p * r + 1.0f;
  union { float f; int i; } s;
  s.i = ((int)n + 127) << 23;
  return p * s.f;
}

// y = x W^T + b (ONNX Gemm, transB), then ELU (alpha 1) unless last; 32 outputs at a time
// accumulated in registers over the inputs, with fused multiply-adds (the file is compiled
// with -ffp-contract=off for the float64 controller arithmetic; pi_ll's sums are not bit-equal
// to ONNX Runtime's anyway).
__attribute__((optimize("fp-contract=fast"))) static void dense(const float* wt, const float* b, const float* x, float* y, int nin, int nout,
                  int elu) {
  for (int ob = 0; ob < nout; ob += OB) {
    const int m = nout - ob < OB ? nout - ob : OB;
    float acc[OB];
    for (int o = 0; o < OB; ++o) acc[o] = o < m ? b[ob + o] : 0.0f;
    if (m == OB) {
      for (int i = 0; i < nin; ++i) {
        const float xi = x[i];
        const float* w = wt + (long)i * nout + ob;
        for (int o = 0; o < OB; ++o) acc[o] += w[o] * xi;
      }
    } else {
      for (int i = 0; i < nin; ++i) {
        const float xi = x[i];
        const float* w = wt + (long)i * nout + ob;
        for (int o = 0; o < m; ++o) acc[o] += w[o] * xi;
      }
    }
    if (elu) {
      for (int o = 0; o < OB; ++o) {
        const float v = acc[o];
        const float e = exp_nonpositive(v < 0.0f ? v : 0.0f) - 1.0f;
        acc[o] = v > 0.0f ? v : e;
      }
    }
    for (int o = 0; o < m; ++o) y[ob + o] = acc[o];
  }
}

// pi_ll on one observation (inputs already clipped), output clipped to +-100.
void go2_policy_eval(const go2_policy* net, const float* obs, float* out) {
  float buf[2][MAX_WIDTH];
  const float* in = obs;
  for (int l = 0; l < net->n_layers; ++l) {
    const int last = l == net->n_layers - 1;
    float* y = last ? out : buf[l & 1];
    dense(net->weights_t[l], net->biases[l], in, y, net->dims[l], net->dims[l + 1], !last);
    in = y;
  }
  for (int j = 0; j < net->dims[net->n_layers]; ++j) {
    out[j] = out[j] < -100.0f ? -100.0f : (out[j] > 100.0f ? 100.0f : out[j]);
  }
}

// (vx, vy) in the heading frame and the yaw rate (Go2Sim._body_velocity).
static void body_velocity(const mjData* d, const go2_robot* r, double out[3]) {
  const double* v = d->qvel + r->bv;
  const double* R = d->xmat + 9 * r->trunk;
  const double heading = atan2(R[3], R[0]);
  const double c = cos(heading), s = sin(heading);
  out[0] = c * v[0] + s * v[1];
  out[1] = -s * v[0] + c * v[1];
  out[2] = R[6] * v[3] + R[7] * v[4] + R[8] * v[5];
}

// Go2Sim.write_policy_observation for the command (vx, vy, wz).
static void observation(const mjData* d, go2_robot* r, const double command[3], float* out) {
  double walk[3];
  for (int i = 0; i < 3; ++i) {
    const double c = clampd(command[i], -r->vmax[i], r->vmax[i]);
    r->command[i] += clampd(c - r->command[i], -r->slew[i], r->slew[i]);
  }
  if (r->track_velocity) {
    double measured[3];
    body_velocity(d, r, measured);
    for (int i = 0; i < 3; ++i) {
      r->measured[i] += r->trim_alpha * (measured[i] - r->measured[i]);
      double err = r->command[i] - r->measured[i];
      if (r->use_window && fabs(err) >= r->trim_window[i]) err *= r->trim_outside_gain;
      const double t = r->trim[i] + r->ki_dt[i] * err;
      r->trim[i] = clampd(t, -r->trim_limit[i], r->trim_limit[i]);
      walk[i] = r->command[i] + r->trim[i];
    }
  } else {
    for (int i = 0; i < 3; ++i) walk[i] = r->command[i];
  }
  const double* q = d->qpos + r->bq + 3;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  const double* av = d->qvel + r->bv + 3;
  double o[OBS];
  o[0] = av[0] * r->ang_vel_scale;
  o[1] = av[1] * r->ang_vel_scale;
  o[2] = av[2] * r->ang_vel_scale;
  o[3] = -2 * (x * z - w * y);
  o[4] = -2 * (y * z + w * x);
  o[5] = -(1 - 2 * (x * x + y * y));
  o[6] = walk[0];
  o[7] = walk[1];
  o[8] = walk[2];
  for (int j = 0; j < NJ; ++j) {
    o[9 + j] = d->qpos[r->qadr[j]] - r->default_pose[j];
    o[21 + j] = d->qvel[r->dadr[j]] * r->joint_vel_scale;
    o[33 + j] = r->last_action[j];
  }
  for (int k = 0; k < OBS; ++k) {
    const float f = (float)o[k];
    out[k] = f < -100.0f ? -100.0f : (f > 100.0f ? 100.0f : f);
  }
}

static double yaw_of(const mjData* d, const go2_robot* r) {
  const double* q = d->qpos + r->bq + 3;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
}

// TaskConfig.yaw_hold_scalar: Python's % is a floor modulo (result in [0, 2 pi)).
static double yaw_hold(const go2_robot* r, double yaw) {
  const double two_pi = 2 * M_PI;
  double e = fmod(r->yaw_ref - yaw + M_PI, two_pi);
  if (e < 0) e += two_pi;
  e -= M_PI;
  return clampd(r->yaw_gain * e, -r->yaw_rate_limit, r->yaw_rate_limit);
}

// Go2Sim.fallen after the tick.
static int fallen(const mjData* d, const go2_robot* r) {
  const double z = d->qpos[r->bq + 2];
  if (r->diverged || !isfinite(z)) return 1;
  if (z < r->fall_height || r->floor_contact) return 1;
  return r->min_up > -1.5 && d->xmat[9 * r->trunk + 8] < r->min_up;
}

// One tick of n robots: u_body (n, 2) body-frame (vx, vy); writes pos (n, 2), hit (n), fell (n).
void go2_step(int n, const mjModel* m, mjData* const* datas, go2_robot* const* robots,
              const go2_policy* net, const double* u_body, double* pos, unsigned char* hit,
              unsigned char* fell) {
  float obs[OBS], action[NJ];
  for (int k = 0; k < n; ++k) {
    mjData* d = datas[k];
    go2_robot* r = robots[k];
    const double command[3] = {u_body[2 * k], u_body[2 * k + 1], yaw_hold(r, yaw_of(d, r))};
    observation(d, r, command, obs);
    go2_policy_eval(net, obs, action);
    for (int j = 0; j < NJ; ++j) {
      r->last_action[j] = (double)action[j];
      d->ctrl[r->act[j]] = r->default_pose[j] + r->last_action[j] * r->action_scale[j];
    }
    for (int s = 0; s < r->substeps; ++s) mj_step(m, d);
    if (d->warning[mjWARN_BADQACC].number > 0) r->diverged = 1;
    int touched = 0;
    for (int i = 0; i < r->n_obstacle_sensors; ++i) touched |= d->sensordata[r->obstacle_sensors[i]] != 0;
    r->collided = touched;
    r->floor_contact = d->sensordata[r->floor_sensor] > 0;
    pos[2 * k] = d->qpos[r->bq];
    pos[2 * k + 1] = d->qpos[r->bq + 1];
    hit[k] = (unsigned char)r->collided;
    fell[k] = (unsigned char)fallen(d, r);
  }
}

// The observation of one robot for the command (vx, vy, wz) (advances its slew and trim state
// like the tick does); for tests against Go2Sim.write_policy_observation.
void go2_observation(const mjData* d, go2_robot* r, const double* command, float* out) {
  observation(d, r, command, out);
}

// The heading hold's wz of one robot; for tests against TaskConfig.yaw_hold_scalar.
double go2_yaw_hold(const mjData* d, const go2_robot* r) { return yaw_hold(r, yaw_of(d, r)); }
