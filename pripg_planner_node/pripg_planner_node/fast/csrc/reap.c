/* REAP's hot path as compiled code, bound by fast/reap_kernel.py (ReapConfig.kernel
 * "compiled"; "auto" where it loads).
 *
 * The primitives of reap.py / mpc_problem.py, the same float64 arithmetic in the same order
 * where numpy's order is defined (elementwise expressions, cumulative sums), batched over B
 * environments:
 *
 *   reap_linearize:         MpcProblem.linearize: the halfspaces of eq. (TightenedSets) at the
 *                           predicted states, cylinder tangents with the tie-break rotation;
 *   reap_constraint_values: MpcProblem.constraint_values: eta_i^T u + g_i of
 *                           eq. (Constraintall), structured;
 *   reap_start:             the feasible start of ReapPlanner.plan (warm start, else u = 0,
 *                           else the relaxed rows of a clear robot in a margin);
 *   reap_recovery_push:     ReapPlanner._recovery_push with its _step_is_checked;
 *   reap_iterate:           ReapPlanner._iterate: the Euler steps of the primal-dual flow of
 *                           eq. (REAP) on the barrier of eq. (BarrierFunction), with the
 *                           fraction-to-boundary cap, the Armijo backtracking, the strictness
 *                           guard and the dual step in log-coordinates (reap.py's docstring
 *                           gives the rules), for the whole iteration budget in one call.
 *
 * The differences to the numpy path are rounding only: reductions over rows (numpy may sum
 * them pairwise), the products with H and the linear solve (here through the stage structure
 * of H and of the barrier Hessian, see newton_solve; numpy: dense matmul and LU) and libm's
 * cos/sin/acos/log against numpy's. So iterates agree to float64 rounding
 * (tests/test_reap_kernel.py; an env's stopping test at tol can move by one iteration), and
 * every iterate is checked against the exact rows as in the Python path (the strictness
 * guard), so feasibility never rests on the rounding of either.
 *
 * Layouts (row-major float64): z0 (B, 2); u (B, 2N); lam and c (B, n_rows) with the row
 * order of mpc_problem.py (the N x n_s state rows stage-major, then the N x 4 input rows);
 * a (B, N, n_s, 2), b (B, N, n_s) with n_s = K cylinders then W walls.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* Every iterate keeps eta_i^T u + g_i <= -STRICT_MARGIN (reap.py's STRICT_MARGIN). */
#define STRICT_MARGIN 1e-10
/* Sizes of the stack buffers (reap_kernel.py checks them): horizon N, rows per stage n_s. */
#define MAX_HORIZON 512
#define MAX_STAGE_ROWS 64

typedef struct {
    int N, K, W;                   /* horizon, cylinders, walls */
    double dt, u_max;
    const double *centers;         /* (K, 2) cylinder centres */
    const double *inflation;       /* (K,) inflated radii */
    const double *gdir;            /* (K, 2) unit goal direction of each cylinder */
    const unsigned char *blocked;  /* (K, 2) flank_blocked: (left, right) closed */
    const double *wall_a;          /* (W, 2) */
    const double *wall_b;          /* (W,) */
    const double *stage_scale;     /* (N,) 1 / (dt sqrt(k)) */
    /* the cost Hessian H of J = u^T H u + 2 f^T u through its structure (mpc_problem.py):
     * block (j, l) of H = sum_{k >= max(j, l)} dt^2 Q_k + [j == l] L_u */
    const double *stage_q;         /* (N, 3) dt^2 Q_k as (q00, q01, q11), Q_k of z_{k+1} */
    const double *lu;              /* (3,) L_u as (l00, l01, l11) */
    /* tie-break (MpcProblem.linearize) */
    double tie_angle, cos_cone, cos_blocked_cone, blocked_angle;
    /* flow (ReapConfig) */
    double beta, inv_omega, zeta, zeta_dual, growth_max, lambda_min, lambda_max, tau, armijo,
        backtrack, tol;
    int max_backtracks, dual_predictor;
    /* feasible start and recovery (ReapConfig; the Arena's physical geometry for the checks) */
    double lambda_init, recovery_slack, recovery_gain, robot_radius;
    int warm_start_duals, relax;       /* relax: recovery is "relax" or "relax_push" */
    const double *obstacle_radius;     /* (K,) physical cylinder radii (Arena.obstacle_radii) */
    const double *arena_wall_b;        /* (W,) the walls themselves: Arena.wall_halfspaces(0) */
} reap_problem;

long reap_struct_size(void) { return (long)sizeof(reap_problem); }

static double now_s(void) {
    /* time.perf_counter's clock on Linux */
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

double reap_clock(void) { return now_s(); }

/* ------------------------------------------------------------------ eq. (TightenedSets) */
/* The halfspaces a^T z + b <= 0 (n_s of them: cylinders, then walls) linearized at z. */
static void linearize_point(const reap_problem *p, double zx, double zy, double *aq, double *bq) {
    const int K = p->K, W = p->W;
    for (int j = 0; j < K; j++) {
        const double cx = p->centers[2 * j], cy = p->centers[2 * j + 1];
        const double gx = p->gdir[2 * j], gy = p->gdir[2 * j + 1];
        const double r = p->inflation[j];
        const double vx = zx - cx, vy = zy - cy;
        const double d = sqrt(vx * vx + vy * vy);
        const double safe_d = d > 1e-12 ? d : 1e-12;
        double nx, ny;
        if (d > 1e-9) {
            nx = vx / safe_d;
            ny = vy / safe_d;
        } else {
            nx = -gx;
            ny = -gy;
        }
        if (p->tie_angle > 0.0) {
            const double cos_behind = -(nx * gx + ny * gy);
            const double cross = gx * ny - gy * nx;
            const int left = cross > 1e-12;
            const int own = left ? p->blocked[2 * j] : p->blocked[2 * j + 1];
            const int other = left ? p->blocked[2 * j + 1] : p->blocked[2 * j];
            const int redirect = own && !other;
            const double cos_cone = redirect ? p->cos_blocked_cone : p->cos_cone;
            const double den = 1.0 - cos_cone > 1e-12 ? 1.0 - cos_cone : 1e-12;
            double w = (cos_behind - cos_cone) / den;
            w = w < 0.0 ? 0.0 : (w > 1.0 ? 1.0 : w);
            const double angle = redirect ? p->blocked_angle : p->tie_angle;
            const double aw = angle * w;
            if (aw > 0.0) { /* else delta = +-0: the rotation leaves n exactly as it is */
                double sense = left ? -1.0 : 1.0;
                if (redirect) sense = -sense;
                double ratio = (r + 1e-3) / safe_d;
                ratio = ratio < -1.0 ? -1.0 : (ratio > 1.0 ? 1.0 : ratio);
                const double cap = acos(ratio);
                const double delta = sense * (aw < cap ? aw : cap);
                const double cd = cos(delta), sd = sin(delta);
                const double rx = cd * nx - sd * ny, ry = sd * nx + cd * ny;
                nx = rx;
                ny = ry;
            }
        }
        /* n^T (z - c) >= r  <=>  (-n)^T z + (n^T c + r) <= 0 */
        aq[2 * j] = -nx;
        aq[2 * j + 1] = -ny;
        bq[j] = (nx * cx + ny * cy) + r;
    }
    for (int w = 0; w < W; w++) {
        aq[2 * (K + w)] = p->wall_a[2 * w];
        aq[2 * (K + w) + 1] = p->wall_a[2 * w + 1];
        bq[K + w] = p->wall_b[w];
    }
}

void reap_linearize(const reap_problem *p, int n_points, const double *z_lin, double *a,
                    double *b) {
    const int ns = p->K + p->W;
    for (int q = 0; q < n_points; q++)
        linearize_point(p, z_lin[2 * q], z_lin[2 * q + 1], a + (long)q * ns * 2, b + (long)q * ns);
}

/* ------------------------------------------------------------- eq. (Constraintall) rows */
static void values_one(const reap_problem *p, const double *z0, const double *u,
                       const double *a, const double *b, double *c) {
    const int N = p->N, ns = p->K + p->W;
    double sx = 0.0, sy = 0.0;
    for (int k = 0; k < N; k++) {
        sx += u[2 * k];
        sy += u[2 * k + 1];
        const double zx = z0[0] + p->dt * sx, zy = z0[1] + p->dt * sy;
        const double sc = p->stage_scale[k];
        const double *ak = a + (long)k * ns * 2, *bk = b + (long)k * ns;
        for (int i = 0; i < ns; i++)
            c[k * ns + i] = (ak[2 * i] * zx + ak[2 * i + 1] * zy + bk[i]) * sc;
    }
    double *cu = c + N * ns;
    const double um = p->u_max;
    for (int k = 0; k < N; k++) {
        const double ux = u[2 * k], uy = u[2 * k + 1];
        cu[4 * k] = ux - um;
        cu[4 * k + 1] = -ux - um;
        cu[4 * k + 2] = uy - um;
        cu[4 * k + 3] = -uy - um;
    }
}

void reap_constraint_values(const reap_problem *p, int B, const double *z0, const double *u,
                            const double *a, const double *b, double *c) {
    const int N = p->N, ns = p->K + p->W, rows = N * ns + 4 * N;
    for (int e = 0; e < B; e++)
        values_one(p, z0 + 2 * e, u + (long)e * 2 * N, a + (long)e * N * ns * 2,
                   b + (long)e * N * ns, c + (long)e * rows);
}

/* ------------------------------------------------------- feasible start and recovery */
static double max_row(const double *c, int rows) {
    double m = -INFINITY;
    for (int i = 0; i < rows; i++)
        if (c[i] > m || c[i] != c[i]) m = c[i]; /* NaN wins, as in numpy's max */
    return m;
}

/* The rows of eq. (TightenedSets) linearized at z_0 for every stage (linearize_at_rest). */
static void linearize_at_rest(const reap_problem *p, const double *z0, double *a, double *b) {
    const int N = p->N, ns = p->K + p->W;
    linearize_point(p, z0[0], z0[1], a, b);
    for (int k = 1; k < N; k++) {
        memcpy(a + (long)k * ns * 2, a, sizeof(double) * ns * 2);
        memcpy(b + (long)k * ns, b, sizeof(double) * ns);
    }
}

/* ReapPlanner.plan's feasible start, per env: the warm start (u_warm, lam_warm where has_warm,
 * the duals only with warm_start_duals) re-linearized around its own prediction; if that is
 * not strictly feasible, u = 0 linearized at z_0; if that is not either and the robot is clear
 * (clear[e]: not Arena.in_collision(z_0)) and recovery relaxes, the rows z_0 violates (or
 * nearly) moved to pass recovery_slack beyond z_0 (ReapPlanner._relax_violated), feasible
 * and recovering where u = 0 then satisfies every row. Writes u, lam, a, b and the flags. */
void reap_start(const reap_problem *p, int B, const double *z0, const double *u_warm,
                const double *lam_warm, const unsigned char *has_warm,
                const unsigned char *clear, double *u, double *lam, double *a, double *b,
                double *c, unsigned char *feasible, unsigned char *recovering) {
    const int N = p->N, ns = p->K + p->W, n = 2 * N, rows = N * ns + 4 * N;
    double z_lin[2 * MAX_HORIZON];
    for (int e = 0; e < B; e++) {
        const double *ze = z0 + 2 * e;
        double *ue = u + (long)e * n, *le = lam + (long)e * rows;
        double *ae = a + (long)e * N * ns * 2, *be = b + (long)e * N * ns;
        const int warm = has_warm[e] != 0;
        for (int i = 0; i < n; i++) ue[i] = warm ? u_warm[(long)e * n + i] : 0.0;
        for (int i = 0; i < rows; i++)
            le[i] = warm && p->warm_start_duals ? lam_warm[(long)e * rows + i] : p->lambda_init;
        double sx = 0.0, sy = 0.0; /* MpcProblem.predict */
        for (int k = 0; k < N; k++) {
            sx += ue[2 * k];
            sy += ue[2 * k + 1];
            z_lin[2 * k] = ze[0] + p->dt * sx;
            z_lin[2 * k + 1] = ze[1] + p->dt * sy;
        }
        for (int k = 0; k < N; k++)
            linearize_point(p, z_lin[2 * k], z_lin[2 * k + 1], ae + (long)k * ns * 2, be + (long)k * ns);
        values_one(p, ze, ue, ae, be, c);
        int ok = max_row(c, rows) < -STRICT_MARGIN;
        recovering[e] = 0;
        if (!ok) { /* cold: u = 0 at rest */
            for (int i = 0; i < n; i++) ue[i] = 0.0;
            for (int i = 0; i < rows; i++) le[i] = p->lambda_init;
            linearize_at_rest(p, ze, ae, be);
            values_one(p, ze, ue, ae, be, c);
            ok = max_row(c, rows) < -STRICT_MARGIN;
        }
        if (!ok && p->relax && clear[e]) { /* recovery start: the violated rows relaxed */
            for (int r = 0; r < N * ns; r++) {
                const double at = ae[2 * r] * ze[0] + ae[2 * r + 1] * ze[1];
                if (at + be[r] > -p->recovery_slack) be[r] = -at - p->recovery_slack;
            }
            values_one(p, ze, ue, ae, be, c);
            ok = max_row(c, rows) < 0.0;
            recovering[e] = (unsigned char)ok;
        }
        feasible[e] = (unsigned char)ok;
    }
}

/* Arena clearances of a position: min over cylinders and walls of the distance to the surface
 * (Arena.obstacle_distances, Arena.wall_distances), and whether a disc of robot_radius there
 * touches one (Arena.in_collision). */
static double clearance(const reap_problem *p, double x, double y, int *collides) {
    double m = INFINITY;
    int hit = 0;
    for (int j = 0; j < p->K; j++) {
        const double d = hypot(x - p->centers[2 * j], y - p->centers[2 * j + 1]) - p->obstacle_radius[j];
        hit |= d <= p->robot_radius;
        if (d < m) m = d;
    }
    for (int w = 0; w < p->W; w++) {
        const double d = -((x * p->wall_a[2 * w] + y * p->wall_a[2 * w + 1]) + p->arena_wall_b[w]);
        hit |= d <= p->robot_radius;
        if (d < m) m = d;
    }
    *collides = hit;
    return m;
}

/* ReapPlanner._recovery_push for n robots: u_plan plus recovery_gain times the depth in each
 * tightened margin along the cylinder's radial or the wall's inward normal, clipped to the
 * box, kept only where ReapPlanner._step_is_checked passes (rows at z_0 of the first stage);
 * else u_plan. u (n, 2) is written. */
void reap_recovery_push(const reap_problem *p, int n, const double *z0, const double *u_plan,
                        double *u) {
    const int K = p->K, W = p->W, ns = K + W;
    double a[2 * MAX_STAGE_ROWS], b[MAX_STAGE_ROWS];
    for (int e = 0; e < n; e++) {
        const double x = z0[2 * e], y = z0[2 * e + 1];
        double px = 0.0, py = 0.0;
        for (int j = 0; j < K; j++) {
            const double vx = x - p->centers[2 * j], vy = y - p->centers[2 * j + 1];
            const double dist = sqrt(vx * vx + vy * vy), safe = dist > 1e-9 ? dist : 1e-9;
            const double depth = p->inflation[j] - dist > 0.0 ? p->inflation[j] - dist : 0.0;
            px += vx / safe * depth;
            py += vy / safe * depth;
        }
        double wx = 0.0, wy = 0.0;
        for (int w = 0; w < W; w++) {
            double depth = (x * p->wall_a[2 * w] + y * p->wall_a[2 * w + 1]) + p->wall_b[w];
            depth = depth > 0.0 ? depth : 0.0;
            wx += depth * p->wall_a[2 * w];
            wy += depth * p->wall_a[2 * w + 1];
        }
        px -= wx;
        py -= wy;
        const double um = p->u_max;
        double ux = u_plan[2 * e] + p->recovery_gain * px, uy = u_plan[2 * e + 1] + p->recovery_gain * py;
        ux = ux < -um ? -um : (ux > um ? um : ux);
        uy = uy < -um ? -um : (uy > um ? um : uy);
        /* _step_is_checked: no margin z_0 satisfies is violated at z_1 = z_0 + dt u, and no
         * collision at z_1 unless the clearance grows */
        linearize_point(p, x, y, a, b);
        const double x1 = x + p->dt * ux, y1 = y + p->dt * uy;
        int ok = 1;
        for (int i = 0; i < ns; i++) {
            const int satisfied = (a[2 * i] * x + a[2 * i + 1] * y) + b[i] < 0.0;
            if (satisfied && (a[2 * i] * x1 + a[2 * i + 1] * y1) + b[i] >= 0.0) ok = 0;
        }
        int hit0, hit1;
        const double d0 = clearance(p, x, y, &hit0), d1 = clearance(p, x1, y1, &hit1);
        ok = ok && (!hit1 || d1 > d0);
        u[2 * e] = ok ? ux : u_plan[2 * e];
        u[2 * e + 1] = ok ? uy : u_plan[2 * e + 1];
    }
}

/* eta d (ReapPlanner._g_mul), one env */
static void g_mul(const reap_problem *p, const double *d, const double *a, double *out) {
    const int N = p->N, ns = p->K + p->W;
    double sx = 0.0, sy = 0.0;
    for (int k = 0; k < N; k++) {
        sx += d[2 * k];
        sy += d[2 * k + 1];
        const double dzx = p->dt * sx, dzy = p->dt * sy, sc = p->stage_scale[k];
        const double *ak = a + (long)k * ns * 2;
        for (int i = 0; i < ns; i++) out[k * ns + i] = (ak[2 * i] * dzx + ak[2 * i + 1] * dzy) * sc;
    }
    double *ou = out + N * ns;
    for (int k = 0; k < N; k++) {
        ou[4 * k] = d[2 * k];
        ou[4 * k + 1] = -d[2 * k];
        ou[4 * k + 2] = d[2 * k + 1];
        ou[4 * k + 3] = -d[2 * k + 1];
    }
}

/* eta^T v (ReapPlanner._gt_mul), one env; out (2N) */
static void gt_mul(const reap_problem *p, const double *v, const double *a, double *out) {
    const int N = p->N, ns = p->K + p->W;
    const double *vu = v + N * ns;
    double wx = 0.0, wy = 0.0; /* u_j collects the stages k >= j */
    for (int k = N - 1; k >= 0; k--) {
        const double *ak = a + (long)k * ns * 2, *vk = v + k * ns;
        double sx = 0.0, sy = 0.0;
        for (int i = 0; i < ns; i++) {
            sx += vk[i] * ak[2 * i];
            sy += vk[i] * ak[2 * i + 1];
        }
        const double f = p->dt * p->stage_scale[k];
        wx += sx * f;
        wy += sy * f;
        out[2 * k] = wx + (vu[4 * k] - vu[4 * k + 1]);
        out[2 * k + 1] = wy + (vu[4 * k + 2] - vu[4 * k + 3]);
    }
}

/* H v through the structure of H: y_k = sum_{l <= k} v_l, then
 * (H v)_j = sum_{k >= j} dt^2 Q_k y_k + L_u v_j. Returns v^T H v as well. */
static double h_mul(const reap_problem *p, const double *v, double *y, double *out) {
    const int N = p->N;
    double sx = 0.0, sy = 0.0;
    for (int k = 0; k < N; k++) {
        sx += v[2 * k];
        sy += v[2 * k + 1];
        y[2 * k] = sx;
        y[2 * k + 1] = sy;
    }
    const double *lu = p->lu;
    double rx = 0.0, ry = 0.0, vhv = 0.0;
    for (int k = N - 1; k >= 0; k--) {
        const double *q = p->stage_q + 3 * k, yx = y[2 * k], yy = y[2 * k + 1];
        const double qx = q[0] * yx + q[1] * yy, qy = q[1] * yx + q[2] * yy;
        rx += qx;
        ry += qy;
        const double vx = v[2 * k], vy = v[2 * k + 1];
        const double lx = lu[0] * vx + lu[1] * vy, ly = lu[1] * vx + lu[2] * vy;
        out[2 * k] = rx + lx;
        out[2 * k + 1] = ry + ly;
        vhv += (yx * qx + yy * qy) + (vx * lx + vy * ly);
    }
    return vhv;
}

/* The primal flow's direction: solve M x = g with the barrier Hessian metric
 *   M = 2H + eta^T diag(wt) eta,   wt_i = lam_i beta^2 / s_i^2   (ReapPlanner._gt_w_g + 2H),
 * in place of g. M has the structure of H: block (j, l) = sum_{k >= max(j, l)} P_k + [j == l] E_j
 * with the stage weights P_k = 2 dt^2 Q_k + (dt scale_k)^2 sum_i wt_ki a_ki a_ki^T (the state rows
 * of z_{k+1}) and E_j = 2 L_u + diag(wt of the input rows of u_j), i.e. M = T^T P T + E with
 * T x = (x_0, x_0 + x_1, ...). So M x = g is the stagewise (Riccati) elimination of an LQ
 * problem in O(N) 2 x 2 blocks instead of a dense 2N x 2N factorization: the same solution as
 * numpy.linalg.solve up to rounding. With y_j = sum_{l <= j} x_l and r_j = sum_{k >= j} P_k y_k,
 * row j reads r_j + E_j x_j = g_j; backwards r_j = A_j y_{j-1} + b_j, with
 *   G_j = P_j + A_{j+1},  F_j = E_j + G_j,  A_j = G_j F_j^{-1} E_j (= G_j - G_j F_j^{-1} G_j),
 *   b_j = b_{j+1} + G_j F_j^{-1} (g_j - b_{j+1}),  A_N = 0, b_N = 0,
 * then forwards x_j = F_j^{-1} (g_j - b_{j+1} - G_j y_{j-1}), y_{-1} = 0.
 * stage (8 N): per stage G_j and F_j^{-1} (symmetric, 3 each) and g_j - b_{j+1} (2), kept
 * for the forward pass. */
static void newton_solve(const reap_problem *p, const double *wt, const double *a, double *g,
                         double *stage) {
    const int N = p->N, ns = p->K + p->W;
    const double *wu = wt + N * ns, *lu = p->lu;
    double a00 = 0.0, a01 = 0.0, a11 = 0.0, bx = 0.0, by = 0.0;
    for (int j = N - 1; j >= 0; j--) {
        const double *aj = a + (long)j * ns * 2, *wj = wt + j * ns, *q = p->stage_q + 3 * j;
        double s00 = 0.0, s01 = 0.0, s11 = 0.0;
        for (int i = 0; i < ns; i++) {
            const double a0 = aj[2 * i], a1 = aj[2 * i + 1];
            const double wa0 = wj[i] * a0, wa1 = wj[i] * a1;
            s00 += wa0 * a0;
            s01 += wa0 * a1;
            s11 += wa1 * a1;
        }
        const double fs = p->dt * p->stage_scale[j], f2 = fs * fs;
        const double g00 = (s00 * f2 + 2.0 * q[0]) + a00, g01 = (s01 * f2 + 2.0 * q[1]) + a01;
        const double g11 = (s11 * f2 + 2.0 * q[2]) + a11;
        const double e00 = 2.0 * lu[0] + (wu[4 * j] + wu[4 * j + 1]), e01 = 2.0 * lu[1];
        const double e11 = 2.0 * lu[2] + (wu[4 * j + 2] + wu[4 * j + 3]);
        const double f00 = e00 + g00, f01 = e01 + g01, f11 = e11 + g11;
        const double det = f00 * f11 - f01 * f01;
        const double i00 = f11 / det, i01 = -f01 / det, i11 = f00 / det; /* F^{-1} */
        const double tx = g[2 * j] - bx, ty = g[2 * j + 1] - by;
        /* K = G F^{-1} */
        const double k00 = g00 * i00 + g01 * i01, k01 = g00 * i01 + g01 * i11;
        const double k10 = g01 * i00 + g11 * i01, k11 = g01 * i01 + g11 * i11;
        double *st = stage + 8 * j;
        st[0] = g00; st[1] = g01; st[2] = g11;
        st[3] = i00; st[4] = i01; st[5] = i11;
        st[6] = tx; st[7] = ty;
        bx += k00 * tx + k01 * ty;
        by += k10 * tx + k11 * ty;
        /* A = K E, symmetric in exact arithmetic: average the off-diagonal */
        a00 = k00 * e00 + k01 * e01;
        a11 = k10 * e01 + k11 * e11;
        a01 = 0.5 * ((k00 * e01 + k01 * e11) + (k10 * e00 + k11 * e01));
    }
    double yx = 0.0, yy = 0.0;
    for (int j = 0; j < N; j++) {
        const double *st = stage + 8 * j;
        const double rx = st[6] - (st[0] * yx + st[1] * yy);
        const double ry = st[7] - (st[1] * yx + st[2] * yy);
        const double xx = st[3] * rx + st[4] * ry, xy = st[4] * rx + st[5] * ry;
        g[2 * j] = xx;
        g[2 * j + 1] = xy;
        yx += xx;
        yy += xy;
    }
}

/* ---------------------------------------------------------------------- eq. (REAP) */
typedef struct {
    double *s, *wt, *grad_j, *grad, *hv, *y, *stage, *d, *gd, *log_s, *u_try, *c_try, *lam_new;
} workspace;

/* One iteration of one env (ReapPlanner._iterate's loop body). Returns 1 when the env
 * converged (primal step and dual change below tol). */
static int iterate_one(const reap_problem *p, const workspace *ws, const double *z0,
                       const double *f, double *u, double *lam, const double *a,
                       const double *b, double *c) {
    const int N = p->N, ns = p->K + p->W, n = 2 * N, rows = N * ns + 4 * N;
    const double beta = p->beta, io = p->inv_omega;
    double *s = ws->s, *wt = ws->wt, *grad_j = ws->grad_j, *grad = ws->grad, *d = ws->d;
    double *gd = ws->gd, *log_s = ws->log_s, *u_try = ws->u_try, *c_try = ws->c_try;
    double *lam_new = ws->lam_new;
    for (int i = 0; i < rows; i++) s[i] = 1.0 - beta * (c[i] + io);
    /* grad_J = 2 H u + 2 f;  grad = grad_J + eta^T (lam beta / s) */
    h_mul(p, u, ws->y, ws->hv);
    for (int i = 0; i < n; i++) grad_j[i] = 2.0 * ws->hv[i] + 2.0 * f[i];
    for (int i = 0; i < rows; i++) wt[i] = lam[i] * beta / s[i];
    gt_mul(p, wt, a, grad);
    for (int i = 0; i < n; i++) grad[i] = grad_j[i] + grad[i];
    /* d = -zeta M^{-1} grad in the barrier Hessian metric M = 2H + eta^T diag(lam beta^2 / s^2) eta */
    for (int i = 0; i < rows; i++) wt[i] = lam[i] * beta * beta / (s[i] * s[i]);
    memcpy(d, grad, sizeof(double) * n);
    newton_solve(p, wt, a, d, ws->stage);
    for (int i = 0; i < n; i++) d[i] = -p->zeta * d[i];
    g_mul(p, d, a, gd);
    /* (1) fraction-to-boundary: c + alpha gd <= (1 - tau) c < 0 */
    double rmin = INFINITY;
    for (int i = 0; i < rows; i++)
        if (gd[i] > 0.0) {
            const double r = -(c[i] + STRICT_MARGIN) / gd[i];
            if (r < rmin) rmin = r;
        }
    const double tr = p->tau * rmin;
    const double alpha_max = 1.0 < tr ? 1.0 : tr;
    /* (2) Armijo backtracking on B(., lambda) */
    const double dhd = h_mul(p, d, ws->y, ws->hv);
    double gjd = 0.0, gbd = 0.0;
    for (int i = 0; i < n; i++) {
        gjd += grad_j[i] * d[i];
        gbd += grad[i] * d[i];
    }
    for (int i = 0; i < rows; i++) log_s[i] = log(s[i]);
    double alpha = 0.0, at = alpha_max;
    for (int t = 0; t <= p->max_backtracks; t++) {
        int okd = 1;
        double dbar = 0.0;
        for (int i = 0; i < rows; i++) {
            const double sc = 1.0 - beta * (c[i] + at * gd[i] + io);
            if (!(sc > 0.0)) {
                okd = 0;
                break;
            }
            dbar += lam[i] * (log(sc) - log_s[i]);
        }
        if (okd) {
            const double dphi = at * gjd + at * at * dhd + (-dbar);
            if (dphi <= p->armijo * at * gbd) {
                alpha = at;
                break;
            }
        }
        at *= p->backtrack;
    }
    /* the strictness guard on the exact rows */
    for (int i = 0; i < n; i++) u_try[i] = u[i] + alpha * d[i];
    values_one(p, z0, u_try, a, b, c_try);
    int keep = 0;
    for (int i = 0; i < rows; i++)
        if (c_try[i] >= -STRICT_MARGIN) {
            keep = 1;
            break;
        }
    if (keep) {
        alpha = 0.0;
    } else {
        memcpy(u, u_try, sizeof(double) * n);
        memcpy(c, c_try, sizeof(double) * rows);
    }
    double step_max = 0.0;
    for (int i = 0; i < n; i++) {
        const double st = fabs(alpha * d[i]);
        if (st > step_max) step_max = st;
    }
    /* dual: Euler step of eq. (REAP) in log-coordinates, projection Psi = clip */
    const double floor_s = 1.0 / p->growth_max;
    double dlam = 0.0;
    for (int i = 0; i < rows; i++) {
        double sn = p->dual_predictor ? 1.0 - beta * (c[i] - alpha * gd[i] + gd[i] + io)
                                      : 1.0 - beta * (c[i] + io);
        if (sn < floor_s) sn = floor_s;
        const double g = p->zeta_dual == 1.0 ? 1.0 / sn : pow(sn, -p->zeta_dual);
        double ln = lam[i] * g;
        ln = ln < p->lambda_min ? p->lambda_min : (ln > p->lambda_max ? p->lambda_max : ln);
        const double dl = fabs(ln - lam[i]);
        if (dl > dlam) dlam = dl;
        lam_new[i] = ln;
    }
    memcpy(lam, lam_new, sizeof(double) * rows);
    return step_max < p->tol && dlam * beta < p->tol;
}

/* Up to max_iter iterations of every env still active (active[e] != 0), stopping early at
 * the deadline (perf_counter seconds; INFINITY for none), checked before each iteration as in
 * the Python path. u, lam, iters and active are updated in place; c is the caller's workspace
 * (B, n_rows). Returns the iterations run (0 .. max_iter), or -1 when out of memory. */
int reap_iterate(const reap_problem *p, int B, const double *z0, const double *f, double *u,
                 double *lam, const double *a, const double *b, double *c, int max_iter,
                 double deadline, long long *iters, unsigned char *active) {
    const int N = p->N, ns = p->K + p->W, n = 2 * N, rows = N * ns + 4 * N;
    const long need = 6L * rows + 7L * n + 8L * N;
    double *buf = malloc(sizeof(double) * need);
    if (!buf) return -1;
    workspace ws;
    double *q = buf;
    ws.s = q; q += rows;
    ws.wt = q; q += rows;
    ws.gd = q; q += rows;
    ws.log_s = q; q += rows;
    ws.c_try = q; q += rows;
    ws.lam_new = q; q += rows;
    ws.grad_j = q; q += n;
    ws.grad = q; q += n;
    ws.d = q; q += n;
    ws.u_try = q; q += n;
    ws.hv = q; q += n;
    ws.y = q; q += n;
    ws.stage = q;
    reap_constraint_values(p, B, z0, u, a, b, c);
    const int timed = deadline < INFINITY;
    int k = 0;
    for (; k < max_iter; k++) {
        if (timed && now_s() >= deadline) break;
        int any = 0;
        for (int e = 0; e < B; e++) {
            if (!active[e]) continue;
            const int done = iterate_one(p, &ws, z0 + 2 * e, f + (long)e * n, u + (long)e * n,
                                         lam + (long)e * rows, a + (long)e * N * ns * 2,
                                         b + (long)e * N * ns, c + (long)e * rows);
            iters[e] += 1;
            if (done) active[e] = 0;
            any |= active[e];
        }
        if (!any) {
            k++;
            break;
        }
    }
    free(buf);
    return k;
}
