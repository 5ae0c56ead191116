/* The SAC update of sac.py as compiled code, bound by fast/kernel.py (SACConfig.update_kernel
 * "compiled"; "auto" on a CPU).
 *
 * The same math as the manual update (fast/manual.py: hand-written backward, its gradients
 * written out in that module's docstring, networks.py's per-layer rules), in two phases:
 *
 *   sac_forward:  actor forward over [s'; s] and the reparameterized samples u~', u~ (noise
 *                 from the caller), the soft Bellman target y, the critic step (forward,
 *                 backward, Adam) and the actor step's forward through the updated critics:
 *                 q_pi = min_j Q_j(s, u~) and which critic is the minimum.
 *   sac_backward: the actor step's backward from the upstream gradients of u~, log pi, q_pi
 *                 and mu (plain SAC: dL/dlog pi = alpha / B, dL/dq_pi = -1 / B), the actor's
 *                 Adam step, the temperature step and the Polyak step.
 *
 * Plain SAC calls sac_update (both), and so does P2P-SAC: with call->anchor, sac_update adds
 * the anchor term of its actor loss (p2p_anchor_grad below; p2p_sac.py is the reference), the
 * gate's q_dagger = min_j Q_j(s, u_dagger) computed by sac_forward. For another subclass's extra
 * actor loss (Accelerated SAC's pseudo-label loss) fast/kernel.py calls the two phases and
 * computes the loss between them from the head outputs written to the caller's tensors: its
 * gradient w.r.t. mu in closed form (actor_extra_grad), else by autograd over actor_extra_loss.
 *
 * The matmuls go to the BLAS sgemm that torch itself uses (MKL's sgemm_ in libtorch_cpu,
 * passed in by the caller); everything else is fused loops over the matmul outputs: bias +
 * activation in one pass, activation derivative + bias gradient in one pass, one Adam pass
 * per tensor. The saving over the manual update is the ~530 separate kernel calls and the
 * Python between them, not arithmetic. All arithmetic is float32; sums run in another order
 * than torch's, so results agree with sac.py's autograd update to float32 rounding
 * (tests/test_sac.py).
 *
 * Layouts are those of the torch tensors (no copies): actor trunk and heads nn.Linear (out,
 * in) weights; critic weights (k, in, out), biases (k, 1, out); a mini-batch as rows of
 * `stride` floats (the packed replay rows). Row-major throughout.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_HIDDEN 8
#define MAX_CRITICS 4

enum { ACT_RELU = 0, ACT_TANH = 1, ACT_ELU = 2 };

/* Fortran BLAS sgemm (column-major), as exported by libtorch_cpu. */
typedef void (*sgemm_fn)(const char *, const char *, const int *, const int *, const int *,
                         const float *, const float *, const int *, const float *, const int *,
                         const float *, float *, const int *);

typedef struct {
    float *p, *g, *m, *v; /* parameter, its gradient, Adam's exp_avg and exp_avg_sq */
    long numel;
} sac_param;

typedef struct {
    double lr, beta1, beta2, eps;
    float *step; /* FusedAdam.step_count (a float32 0-d tensor), incremented here */
} sac_adam;

typedef struct {
    int obs_dim, act_dim, n_hidden, activation, n_critics;
    int hidden[MAX_HIDDEN];
    /* actor: trunk layers (hidden[i], in), heads (act_dim, last) */
    sac_param actor_w[MAX_HIDDEN], actor_b[MAX_HIDDEN];
    sac_param mean_w, mean_b, log_std_w, log_std_b;
    /* critics: n_hidden + 1 layers of (k, in, out) and (k, 1, out); targets alike */
    sac_param critic_w[MAX_HIDDEN + 1], critic_b[MAX_HIDDEN + 1];
    float *target_w[MAX_HIDDEN + 1], *target_b[MAX_HIDDEN + 1];
    sac_param log_alpha; /* one element */
    const float *action_scale, *action_bias;
    float log_std_min, log_std_max;
    sgemm_fn sgemm;
} sac_model;

/* P2P-SAC's anchor term of the actor loss in sac_update (p2p_sac.py, the reference): its
 * settings, and its metrics written back */
typedef struct {
    float beta, gate_temperature, logit_margin; /* beta_t, tau_g, 1 - L of eq. (PlannerLogit) */
    int maturity;                               /* M_t */
    int soft_value;   /* the gate's V: 1 eq. (SoftValue), 0 min_j Q_j(s, u~) (gate_value "q") */
    const float *u_low, *u_high;                /* (p) the action bounds */
    float anchor, gate_mean, valid_fraction, logit_mse;
} p2p_anchor;

typedef struct {
    int n, stride; /* rows; floats between consecutive rows of the batch views */
    const float *obs, *action, *reward, *next_obs, *terminated;
    const float *noise; /* (2n, p): rows [0, n) for s', [n, 2n) for s */
    float gamma, polyak, target_entropy;
    int autotune_alpha;
    sac_adam actor_adam, critic_adam, alpha_adam;
    /* sac_backward's upstream gradients: arrays (may be NULL) or, for log pi and q_pi when
     * the array is NULL, the scalar */
    const float *g_action, *g_log_pi, *g_q_pi, *g_mu;
    float g_log_pi_scalar, g_q_pi_scalar;
    /* sac_forward's head outputs for the actor step (may be NULL): mu, u~ (n, p), log pi,
     * q_pi (n) of the rows of s */
    float *out_mu, *out_action, *out_log_pi, *out_q_pi;
    /* u_dagger and h (planner_valid) as rows of `stride` floats. With out_q_dagger, or the
     * anchor once mature, sac_forward computes q_dagger = min_j Q_j(s, u_dagger) (n) through
     * the updated critics (P2P-SAC's gate, eq. PlannerAdvantage) */
    const float *planner_action, *planner_valid;
    float *out_q_dagger;
    /* sac_update with the anchor (NULL: plain SAC) */
    p2p_anchor *anchor;
    /* results: critic loss, SAC actor loss, alpha loss, alpha, entropy, mean Q */
    float critic_loss, sac_loss, alpha_loss, alpha, entropy, q_mean;
} sac_call;

typedef struct {
    int n;
    float *x2;                              /* (2n, obs) actor input [s'; s] */
    float *a[MAX_HIDDEN];                   /* (2n, hidden[i]) actor activations */
    float *head_t;                          /* (2p, 2n) heads' pre-activations, transposed */
    float *u2, *log_pi2;                    /* (2n, p), (2n) samples and log pi */
    float *mu_s;                            /* (n, p) mu of the rows of s */
    float *du_draw, *dlogpi_draw, *draw_dlogstd, *dlogstd_dz; /* (n, p) sample jacobian */
    float *xc;                              /* (n, obs + p) critic input */
    float *c[MAX_CRITICS][MAX_HIDDEN];      /* (n, hidden[i]) critic activations */
    float *q, *y, *dq;                      /* (k, n), (n), (n) */
    int *argmin;                            /* (n) */
    float *d0, *d1;                         /* (n, hmax) backward scratch */
    float *g_u, *g_raw, *g_z;               /* (n, p) */
    float *q_dagger, *g_anchor;             /* (n), (n, p) */
    int *rows;                              /* (n) the rows whose minimum is one critic */
    float *gathered, *g_u_rows;             /* (n, hmax), (n, p) those rows' values */
} sac_workspace;

/* sizeof the structs that the caller lays out (fast/kernel.py checks its ctypes copies) */
void sac_struct_sizes(long *out) {
    out[0] = (long)sizeof(sac_model);
    out[1] = (long)sizeof(sac_call);
    out[2] = (long)sizeof(p2p_anchor);
}

/* ------------------------------------------------------------------------- helpers */
/* The widest hidden layer (1 without hidden layers): the row width of the scratch buffers. */
static int max_hidden(const sac_model *md) {
    int hmax = 1;
    for (int i = 0; i < md->n_hidden && i < MAX_HIDDEN; i++)
        hmax = md->hidden[i] > hmax ? md->hidden[i] : hmax;
    return hmax;
}

/* q[r] = min_j q_j[r] over the k rows of (k, n) */
static void min_over_critics(const float *q, int k, int n, float *out) {
    for (int r = 0; r < n; r++) {
        float qmin = q[r];
        for (int j = 1; j < k; j++) qmin = fminf(qmin, q[(long)j * n + r]);
        out[r] = qmin;
    }
}

/* Row-major C (M x N, ldc) = alpha op(A) op(B) + beta C with op(A) M x K: the column-major
 * sgemm of C^T = op(B)^T op(A)^T, i.e. the operands swapped. */
static void gemm(const sac_model *md, int ta, int tb, int M, int N, int K, float alpha,
                 const float *A, int lda, const float *B, int ldb, float beta, float *C,
                 int ldc) {
    const char ca = tb ? 'T' : 'N', cb = ta ? 'T' : 'N';
    if (M <= 0 || N <= 0) return;
    if (K <= 0) { /* sgemm does not scale C for K = 0 on every BLAS */
        for (int r = 0; r < M; r++)
            for (int c = 0; c < N; c++) C[(long)r * ldc + c] *= beta;
        return;
    }
    md->sgemm(&ca, &cb, &N, &M, &K, &alpha, B, &ldb, A, &lda, &beta, C, &ldc);
}

static float softplus(float x) { return x > 20.0f ? x : log1pf(expf(x)); } /* torch's threshold */

/* h = act(h + b), row-wise over (rows, cols) */
static void bias_act(float *h, const float *b, int rows, int cols, int act) {
    for (int r = 0; r < rows; r++) {
        float *row = h + (long)r * cols;
        if (act == ACT_RELU) {
            for (int c = 0; c < cols; c++) {
                const float v = row[c] + b[c];
                row[c] = v > 0.0f ? v : 0.0f;
            }
        } else if (act == ACT_TANH) {
            for (int c = 0; c < cols; c++) row[c] = tanhf(row[c] + b[c]);
        } else {
            for (int c = 0; c < cols; c++) {
                const float v = row[c] + b[c];
                row[c] = v > 0.0f ? v : expm1f(v);
            }
        }
    }
}

/* d *= act'(.) from the activation's output h (networks.py's rules), and, with gb, the bias
 * gradient gb = sum over rows of the result. */
static void act_backward(float *d, const float *h, int rows, int cols, int act, float *gb) {
    if (gb) memset(gb, 0, sizeof(float) * cols);
    for (int r = 0; r < rows; r++) {
        float *dr = d + (long)r * cols;
        const float *hr = h + (long)r * cols;
        if (act == ACT_RELU) {
            for (int c = 0; c < cols; c++) dr[c] = hr[c] > 0.0f ? dr[c] : 0.0f;
        } else if (act == ACT_TANH) {
            for (int c = 0; c < cols; c++) dr[c] *= 1.0f - hr[c] * hr[c];
        } else {
            for (int c = 0; c < cols; c++) dr[c] *= hr[c] > 0.0f ? 1.0f : hr[c] + 1.0f;
        }
        if (gb)
            for (int c = 0; c < cols; c++) gb[c] += dr[c];
    }
}

static void col_sum(const float *x, int rows, int cols, float *out) {
    memset(out, 0, sizeof(float) * cols);
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < cols; c++) out[c] += x[(long)r * cols + c];
}

/* Adam (torch's formula: exp_avg lerp, bias corrections in double) over params */
static void adam_step(sac_param *const *params, int count, const sac_adam *opt) {
    *opt->step += 1.0f;
    const double t = *opt->step;
    const double bc1 = 1.0 - pow(opt->beta1, t), bc2 = 1.0 - pow(opt->beta2, t);
    const float step_size = (float)(opt->lr / bc1), bc2_sqrt = (float)sqrt(bc2);
    const float w1 = (float)(1.0 - opt->beta1), b2 = (float)opt->beta2;
    const float w2 = (float)(1.0 - opt->beta2), eps = (float)opt->eps;
    for (int k = 0; k < count; k++) {
        const sac_param *q = params[k];
        float *p = q->p, *m = q->m, *v = q->v;
        const float *g = q->g;
        for (long i = 0; i < q->numel; i++) {
            const float gi = g[i];
            const float mi = m[i] + w1 * (gi - m[i]);
            const float vi = b2 * v[i] + w2 * gi * gi;
            m[i] = mi;
            v[i] = vi;
            p[i] -= step_size * mi / (sqrtf(vi) / bc2_sqrt + eps);
        }
    }
}

/* x[r] = [a[r] (cols_a), b[r] (cols_b)] for rows of strided views a, b */
static void concat_rows(float *x, const float *a, int sa, int cols_a, const float *b, int sb,
                        int cols_b, int rows) {
    for (int r = 0; r < rows; r++) {
        memcpy(x + (long)r * (cols_a + cols_b), a + (long)r * sa, sizeof(float) * cols_a);
        memcpy(x + (long)r * (cols_a + cols_b) + cols_a, b + (long)r * sb, sizeof(float) * cols_b);
    }
}

/* Row-major C (M x N) = A (M x K) B (K x N) through `sgemm`: the caller compares it with its
 * own product before trusting the sgemm (an ILP64 BLAS, say, would read the sizes wrong). */
void sac_gemm_check(void *sgemm, int M, int N, int K, const float *A, const float *B, float *C) {
    sac_model md;
    memset(&md, 0, sizeof(md));
    md.sgemm = (sgemm_fn)sgemm;
    gemm(&md, 0, 0, M, N, K, 1.0f, A, K, B, N, 0.0f, C, N);
}

/* ------------------------------------------------------------------------- critic */
static int critic_in(const sac_model *md, int i) {
    return i == 0 ? md->obs_dim + md->act_dim : md->hidden[i - 1];
}

/* Q_j on ws->xc (n rows) with weights W[i] + j in*out, b[i] + j out: q (n), activations in
 * ws->c[j] (networks.py TwinQCritic.forward_with_activations). */
static void critic_forward(const sac_model *md, sac_workspace *ws, float *const *W,
                           float *const *B, int j, float *q) {
    const int n = ws->n, L = md->n_hidden;
    const float *in = ws->xc;
    for (int i = 0; i < L; i++) {
        const int fi = critic_in(md, i), fo = md->hidden[i];
        gemm(md, 0, 0, n, fo, fi, 1.0f, in, fi, W[i] + (long)j * fi * fo, fo, 0.0f, ws->c[j][i],
             fo);
        bias_act(ws->c[j][i], B[i] + (long)j * fo, n, fo, md->activation);
        in = ws->c[j][i];
    }
    const int fi = critic_in(md, L);
    /* one output: q = h w as an (n, fi) x (fi, 1) sgemm (a plain C dot product does not
     * vectorize without reassociating the sum) */
    const float b = B[L][j];
    gemm(md, 0, 0, n, 1, fi, 1.0f, in, fi, W[L] + (long)j * fi, 1, 0.0f, q, 1);
    for (int r = 0; r < n; r++) q[r] += b;
}

/* Backprop dq = dL/dQ_j (n) through critic j (activations of critic_forward) into its weight
 * and bias gradients, the g of critic_w/critic_b (networks.py TwinQCritic.backward); the critic
 * step. The actor step's dL/du: critic_backward_rows. */
static void critic_backward(const sac_model *md, sac_workspace *ws, int j, const float *dq) {
    const int n = ws->n, L = md->n_hidden, act = md->activation;
    const int fL = critic_in(md, L);
    const float *inL = L ? ws->c[j][L - 1] : ws->xc;
    const float *wL = md->critic_w[L].p + (long)j * fL;
    /* output layer: dW = h^T dq, db = sum dq */
    float *gw = md->critic_w[L].g + (long)j * fL, gb = 0.0f;
    memset(gw, 0, sizeof(float) * fL);
    for (int r = 0; r < n; r++) {
        const float *h = inL + (long)r * fL;
        for (int c = 0; c < fL; c++) gw[c] += h[c] * dq[r];
        gb += dq[r];
    }
    md->critic_b[L].g[j] = gb;
    if (L == 0) return; /* the output layer reads the input directly */
    float *d = ws->d0, *dn = ws->d1;
    for (int r = 0; r < n; r++) /* D = dq w^T (an outer product) */
        for (int c = 0; c < fL; c++) d[(long)r * fL + c] = dq[r] * wL[c];
    act_backward(d, inL, n, fL, act, md->critic_b[L - 1].g + (long)j * fL);
    for (int i = L - 1; i >= 0; i--) {
        const int fi = critic_in(md, i), fo = md->hidden[i];
        const float *in = i ? ws->c[j][i - 1] : ws->xc;
        const float *w = md->critic_w[i].p + (long)j * fi * fo;
        gemm(md, 1, 0, fi, fo, n, 1.0f, in, fi, d, fo, 0.0f,
             md->critic_w[i].g + (long)j * fi * fo, fo);
        if (i > 0) { /* D_prev = D W^T, times act' */
            gemm(md, 0, 1, n, fi, fo, 1.0f, d, fo, w, fo, 0.0f, dn, fi);
            act_backward(dn, in, n, fi, act, md->critic_b[i - 1].g + (long)j * fi);
            float *t = d; d = dn; dn = t;
        }
    }
}

/* The actor step's dL/du through critic j for the m rows ws->rows[0, m) where it is the
 * minimum (dL/dq_j is 0 on the others, torch's min subgradient), with dq (m) theirs: the rows'
 * activations gathered, critic_backward's input path on m rows instead of n, the result added
 * to g_u (n, p) of those rows. */
static void critic_backward_rows(const sac_model *md, sac_workspace *ws, int j, int m,
                                 const float *dq, float *g_u) {
    const int L = md->n_hidden, p = md->act_dim, od = md->obs_dim, act = md->activation;
    const int fL = critic_in(md, L);
    const float *wL = md->critic_w[L].p + (long)j * fL;
    const int *rows = ws->rows;
    if (L == 0) {
        for (int r = 0; r < m; r++)
            for (int a = 0; a < p; a++) g_u[(long)rows[r] * p + a] += dq[r] * wL[od + a];
        return;
    }
    float *d = ws->d0, *dn = ws->d1, *h = ws->gathered;
    for (int r = 0; r < m; r++) {
        memcpy(h + (long)r * fL, ws->c[j][L - 1] + (long)rows[r] * fL, sizeof(float) * fL);
        for (int c = 0; c < fL; c++) d[(long)r * fL + c] = dq[r] * wL[c];
    }
    act_backward(d, h, m, fL, act, NULL);
    for (int i = L - 1; i >= 0; i--) {
        const int fi = critic_in(md, i), fo = md->hidden[i];
        const float *w = md->critic_w[i].p + (long)j * fi * fo;
        if (i > 0) {
            gemm(md, 0, 1, m, fi, fo, 1.0f, d, fo, w, fo, 0.0f, dn, fi);
            for (int r = 0; r < m; r++)
                memcpy(h + (long)r * fi, ws->c[j][i - 1] + (long)rows[r] * fi, sizeof(float) * fi);
            act_backward(dn, h, m, fi, act, NULL);
            float *t = d; d = dn; dn = t;
        } else {
            gemm(md, 0, 1, m, p, fo, 1.0f, d, fo, w + (long)od * fo, fo, 0.0f, ws->g_u_rows, p);
            for (int r = 0; r < m; r++)
                for (int a = 0; a < p; a++)
                    g_u[(long)rows[r] * p + a] += ws->g_u_rows[(long)r * p + a];
        }
    }
}

/* ------------------------------------------------------------------------- actor */
/* pi_theta over ws->x2 (R = 2n rows) and the samples (networks.py SquashedGaussianActor.
 * forward_with_activations, squash_log_std, sample_given_noise, sample_jacobian). */
static void actor_forward_sample(const sac_model *md, sac_workspace *ws, const float *noise) {
    const int n = ws->n, R = 2 * n, p = md->act_dim, L = md->n_hidden;
    const float *in = ws->x2;
    int fi = md->obs_dim;
    for (int i = 0; i < L; i++) {
        const int fo = md->hidden[i];
        gemm(md, 0, 1, R, fo, fi, 1.0f, in, fi, md->actor_w[i].p, fi, 0.0f, ws->a[i], fo);
        bias_act(ws->a[i], md->actor_b[i].p, R, fo, md->activation);
        in = ws->a[i];
        fi = fo;
    }
    /* heads as (p, h) x (h, R) products, transposed (see networks.py) */
    gemm(md, 0, 1, p, R, fi, 1.0f, md->mean_w.p, fi, in, fi, 0.0f, ws->head_t, R);
    gemm(md, 0, 1, p, R, fi, 1.0f, md->log_std_w.p, fi, in, fi, 0.0f, ws->head_t + (long)p * R, R);
    const float c = 0.5f * (md->log_std_max - md->log_std_min), lo = md->log_std_min;
    float log_scale = 0.0f;
    for (int a = 0; a < p; a++) log_scale += logf(md->action_scale[a]);
    const float cst = -p * (0.5f * logf(2.0f * (float)M_PI) + 2.0f * logf(2.0f)) - log_scale;
    for (int r = 0; r < R; r++) {
        float lp = 0.0f;
        for (int a = 0; a < p; a++) {
            const float mu = ws->head_t[(long)a * R + r] + md->mean_b.p[a];
            const float z = ws->head_t[(long)(p + a) * R + r] + md->log_std_b.p[a];
            const float tz = tanhf(z), log_std = lo + c * (tz + 1.0f), std = expf(log_std);
            const float eps = noise[(long)r * p + a], raw = mu + std * eps, tr = tanhf(raw);
            /* log pi per dimension: -log(1 - tanh^2 raw) - eps^2 / 2 - log_std (+ constants) */
            lp += 2.0f * (raw + softplus(-2.0f * raw)) - (log_std + 0.5f * eps * eps);
            ws->u2[(long)r * p + a] = md->action_bias[a] + tr * md->action_scale[a];
            if (r >= n) {
                const long k = (long)(r - n) * p + a;
                ws->mu_s[k] = mu;
                ws->du_draw[k] = (1.0f - tr * tr) * md->action_scale[a];
                ws->dlogpi_draw[k] = 2.0f * tr;
                ws->draw_dlogstd[k] = std * eps;
                ws->dlogstd_dz[k] = (1.0f - tz * tz) * c;
            }
        }
        ws->log_pi2[r] = lp + cst;
    }
}

/* Acting (networks.py SquashedGaussianActor.sample_action, act_deterministic): for `rows`
 * observations, u = bias + tanh(raw) scale with raw = mu + std eps (eps from the caller), or
 * raw = mu without noise. scratch: 2 rows hmax + 2 p rows floats (sac_act_scratch). */
long sac_act_scratch(const sac_model *md, int rows) {
    return 2L * rows * max_hidden(md) + 2L * md->act_dim * rows;
}

int sac_act(const sac_model *md, int rows, const float *obs, const float *noise, float *out,
            float *scratch) {
    const int p = md->act_dim, L = md->n_hidden;
    if (rows < 1 || L < 0 || L > MAX_HIDDEN) return -1;
    const int hmax = max_hidden(md);
    float *buf[2] = {scratch, scratch + (long)rows * hmax};
    float *head_t = scratch + 2L * rows * hmax; /* (2p, rows) */
    const float *in = obs;
    int fi = md->obs_dim;
    for (int i = 0; i < L; i++) {
        const int fo = md->hidden[i];
        gemm(md, 0, 1, rows, fo, fi, 1.0f, in, fi, md->actor_w[i].p, fi, 0.0f, buf[i & 1], fo);
        bias_act(buf[i & 1], md->actor_b[i].p, rows, fo, md->activation);
        in = buf[i & 1];
        fi = fo;
    }
    gemm(md, 0, 1, p, rows, fi, 1.0f, md->mean_w.p, fi, in, fi, 0.0f, head_t, rows);
    if (noise)
        gemm(md, 0, 1, p, rows, fi, 1.0f, md->log_std_w.p, fi, in, fi, 0.0f,
             head_t + (long)p * rows, rows);
    const float c = 0.5f * (md->log_std_max - md->log_std_min), lo = md->log_std_min;
    for (int r = 0; r < rows; r++)
        for (int a = 0; a < p; a++) {
            float raw = head_t[(long)a * rows + r] + md->mean_b.p[a];
            if (noise) {
                const float z = head_t[(long)(p + a) * rows + r] + md->log_std_b.p[a];
                raw += expf(lo + c * (tanhf(z) + 1.0f)) * noise[(long)r * p + a];
            }
            out[(long)r * p + a] = md->action_bias[a] + tanhf(raw) * md->action_scale[a];
        }
    return 0;
}

/* Backprop (g_mu, g_z) (n, p) of the rows of s through heads and trunk into the actor's g
 * (networks.py SquashedGaussianActor.params_backward). */
static void actor_backward(const sac_model *md, sac_workspace *ws, const float *g_mu,
                           const float *g_z) {
    const int n = ws->n, p = md->act_dim, L = md->n_hidden, od = md->obs_dim;
    const int act = md->activation;
    const float *xs = ws->x2 + (long)n * od;
    const int fL = L ? md->hidden[L - 1] : od;
    const float *top = L ? ws->a[L - 1] + (long)n * fL : xs;
    gemm(md, 1, 0, p, fL, n, 1.0f, g_mu, p, top, fL, 0.0f, md->mean_w.g, fL);
    gemm(md, 1, 0, p, fL, n, 1.0f, g_z, p, top, fL, 0.0f, md->log_std_w.g, fL);
    col_sum(g_mu, n, p, md->mean_b.g);
    col_sum(g_z, n, p, md->log_std_b.g);
    if (L == 0) return;
    float *d = ws->d0, *dn = ws->d1;
    gemm(md, 0, 0, n, fL, p, 1.0f, g_mu, p, md->mean_w.p, fL, 0.0f, d, fL);
    gemm(md, 0, 0, n, fL, p, 1.0f, g_z, p, md->log_std_w.p, fL, 1.0f, d, fL);
    act_backward(d, top, n, fL, act, md->actor_b[L - 1].g);
    for (int i = L - 1; i >= 0; i--) {
        const int fo = md->hidden[i], fi = i ? md->hidden[i - 1] : od;
        const float *in = i ? ws->a[i - 1] + (long)n * fi : xs;
        gemm(md, 1, 0, fo, fi, n, 1.0f, d, fo, in, fi, 0.0f, md->actor_w[i].g, fi);
        if (i > 0) {
            gemm(md, 0, 0, n, fi, fo, 1.0f, d, fo, md->actor_w[i].p, fi, 0.0f, dn, fi);
            act_backward(dn, in, n, fi, act, md->actor_b[i - 1].g);
            float *t = d; d = dn; dn = t;
        }
    }
}

/* ------------------------------------------------------------------------- workspace */
static void *alloc(long floats) {
    void *ptr = NULL;
    if (floats < 1) floats = 1;
    if (posix_memalign(&ptr, 64, sizeof(float) * (size_t)floats) != 0) return NULL;
    memset(ptr, 0, sizeof(float) * (size_t)floats);
    return ptr;
}

void sac_workspace_free(sac_workspace *ws) {
    if (!ws) return;
    float **all[] = {&ws->x2, &ws->head_t, &ws->u2, &ws->log_pi2, &ws->mu_s, &ws->du_draw,
                     &ws->dlogpi_draw, &ws->draw_dlogstd, &ws->dlogstd_dz, &ws->xc, &ws->q,
                     &ws->y, &ws->dq, &ws->d0, &ws->d1, &ws->g_u, &ws->g_raw, &ws->g_z,
                     &ws->q_dagger, &ws->g_anchor, &ws->gathered, &ws->g_u_rows};
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++) free(*all[k]);
    for (int i = 0; i < MAX_HIDDEN; i++) {
        free(ws->a[i]);
        for (int j = 0; j < MAX_CRITICS; j++) free(ws->c[j][i]);
    }
    free(ws->argmin);
    free(ws->rows);
    free(ws);
}

/* Buffers for batches of n rows; NULL on a model this code does not take or out of memory. */
sac_workspace *sac_workspace_new(const sac_model *md, int n) {
    if (n < 1 || md->n_hidden < 0 || md->n_hidden > MAX_HIDDEN || md->n_critics < 1 ||
        md->n_critics > MAX_CRITICS || md->act_dim < 1 || md->obs_dim < 1 || !md->sgemm)
        return NULL;
    sac_workspace *ws = calloc(1, sizeof(sac_workspace));
    if (!ws) return NULL;
    const int p = md->act_dim, k = md->n_critics, R = 2 * n;
    const int hmax = max_hidden(md);
    ws->n = n;
    int ok = (ws->x2 = alloc((long)R * md->obs_dim)) && (ws->head_t = alloc(2L * p * R)) &&
             (ws->u2 = alloc((long)R * p)) && (ws->log_pi2 = alloc(R)) &&
             (ws->mu_s = alloc((long)n * p)) && (ws->du_draw = alloc((long)n * p)) &&
             (ws->dlogpi_draw = alloc((long)n * p)) && (ws->draw_dlogstd = alloc((long)n * p)) &&
             (ws->dlogstd_dz = alloc((long)n * p)) &&
             (ws->xc = alloc((long)n * (md->obs_dim + p))) && (ws->q = alloc((long)k * n)) &&
             (ws->y = alloc(n)) && (ws->dq = alloc(n)) && (ws->d0 = alloc((long)n * hmax)) &&
             (ws->d1 = alloc((long)n * hmax)) && (ws->g_u = alloc((long)n * p)) &&
             (ws->g_raw = alloc((long)n * p)) && (ws->g_z = alloc((long)n * p)) &&
             (ws->q_dagger = alloc(n)) && (ws->g_anchor = alloc((long)n * p)) &&
             (ws->gathered = alloc((long)n * hmax)) && (ws->g_u_rows = alloc((long)n * p)) &&
             (ws->rows = calloc((size_t)n, sizeof(int))) &&
             (ws->argmin = calloc((size_t)n, sizeof(int)));
    for (int i = 0; ok && i < md->n_hidden; i++) {
        ok = (ws->a[i] = alloc((long)R * md->hidden[i])) != NULL;
        for (int j = 0; ok && j < k; j++)
            ok = (ws->c[j][i] = alloc((long)n * md->hidden[i])) != NULL;
    }
    if (!ok) {
        sac_workspace_free(ws);
        return NULL;
    }
    return ws;
}

/* ------------------------------------------------------------------------- the update */
int sac_forward(const sac_model *md, sac_workspace *ws, sac_call *call) {
    const int n = ws->n, p = md->act_dim, k = md->n_critics, od = md->obs_dim, st = call->stride;
    if (call->n != n) return -1;
    const float alpha = expf(md->log_alpha.p[0]);
    call->alpha = alpha;

    /* actor forward over [s'; s] and both samples */
    for (int r = 0; r < n; r++) {
        memcpy(ws->x2 + (long)r * od, call->next_obs + (long)r * st, sizeof(float) * od);
        memcpy(ws->x2 + (long)(n + r) * od, call->obs + (long)r * st, sizeof(float) * od);
    }
    actor_forward_sample(md, ws, call->noise);
    const float *log_pi_s = ws->log_pi2 + n, *u_s = ws->u2 + (long)n * p;
    double sum_lp = 0.0;
    for (int r = 0; r < n; r++) sum_lp += log_pi_s[r];
    call->entropy = (float)(-sum_lp / n);
    /* L_alpha = E[-alpha (log pi + H_bar)]; it is also its gradient w.r.t. log_alpha */
    call->alpha_loss = alpha * (call->entropy - call->target_entropy);

    /* y = r + gamma (1 - d) (min_j Q_targ_j(s', u~') - alpha log pi(u~'|s')) */
    concat_rows(ws->xc, call->next_obs, st, od, ws->u2, p, p, n);
    for (int j = 0; j < k; j++)
        critic_forward(md, ws, md->target_w, md->target_b, j, ws->q + (long)j * n);
    min_over_critics(ws->q, k, n, ws->dq); /* dq is free until the critic step */
    for (int r = 0; r < n; r++) {
        const float qmin = ws->dq[r];
        const float discount = (1.0f - call->terminated[(long)r * st]) * call->gamma;
        ws->y[r] = call->reward[(long)r * st] + discount * (qmin - alpha * ws->log_pi2[r]);
    }

    /* critic step: L_Q = sum_j E[(Q_j(s, u) - y)^2], dL_Q/dq_j = 2 (q_j - y) / B */
    concat_rows(ws->xc, call->obs, st, od, call->action, st, p, n);
    float *wp[MAX_HIDDEN + 1], *bp[MAX_HIDDEN + 1];
    for (int i = 0; i <= md->n_hidden; i++) {
        wp[i] = md->critic_w[i].p;
        bp[i] = md->critic_b[i].p;
    }
    double loss = 0.0, qsum = 0.0;
    for (int j = 0; j < k; j++) {
        float *q = ws->q + (long)j * n;
        critic_forward(md, ws, wp, bp, j, q);
        for (int r = 0; r < n; r++) {
            const float res = q[r] - ws->y[r];
            loss += (double)res * res;
            qsum += q[r];
            ws->dq[r] = res * (2.0f / n);
        }
        critic_backward(md, ws, j, ws->dq);
    }
    call->critic_loss = (float)(loss / n);
    call->q_mean = (float)(qsum / ((double)k * n));
    sac_param *cps[2 * (MAX_HIDDEN + 1)] = {0};
    int ncp = 0;
    for (int i = 0; i <= md->n_hidden; i++) {
        cps[ncp++] = (sac_param *)&md->critic_w[i];
        cps[ncp++] = (sac_param *)&md->critic_b[i];
    }
    adam_step(cps, ncp, &call->critic_adam);

    /* q_dagger through the updated critics (before the actor step's forward, whose
     * activations the backward reads) */
    if (call->planner_action && (call->out_q_dagger || (call->anchor && call->anchor->maturity))) {
        concat_rows(ws->xc, call->obs, st, od, call->planner_action, st, p, n);
        for (int j = 0; j < k; j++) critic_forward(md, ws, wp, bp, j, ws->q + (long)j * n);
        min_over_critics(ws->q, k, n, ws->q_dagger);
        if (call->out_q_dagger) memcpy(call->out_q_dagger, ws->q_dagger, sizeof(float) * n);
    }

    /* actor step forward: q_pi = min_j Q_j(s, u~) through the updated critics */
    concat_rows(ws->xc, call->obs, st, od, u_s, p, p, n);
    for (int j = 0; j < k; j++) critic_forward(md, ws, wp, bp, j, ws->q + (long)j * n);
    double sac = 0.0;
    for (int r = 0; r < n; r++) {
        int jmin = 0;
        float qmin = ws->q[r];
        for (int j = 1; j < k; j++)
            if (ws->q[(long)j * n + r] < qmin) { qmin = ws->q[(long)j * n + r]; jmin = j; }
        ws->argmin[r] = jmin;
        ws->y[r] = qmin; /* y is free now: it holds q_pi */
        sac += (double)alpha * log_pi_s[r] - qmin;
    }
    call->sac_loss = (float)(sac / n);
    if (call->out_mu) memcpy(call->out_mu, ws->mu_s, sizeof(float) * n * p);
    if (call->out_action) memcpy(call->out_action, u_s, sizeof(float) * n * p);
    if (call->out_log_pi) memcpy(call->out_log_pi, log_pi_s, sizeof(float) * n);
    if (call->out_q_pi) memcpy(call->out_q_pi, ws->y, sizeof(float) * n);
    return 0;
}

int sac_backward(const sac_model *md, sac_workspace *ws, sac_call *call) {
    const int n = ws->n, p = md->act_dim, k = md->n_critics;
    if (call->n != n) return -1;
    /* dL/du~: the upstream gradient plus dL/dq_pi through the critic that is the minimum */
    if (call->g_action) memcpy(ws->g_u, call->g_action, sizeof(float) * n * p);
    else memset(ws->g_u, 0, sizeof(float) * n * p);
    for (int j = 0; j < k; j++) {
        int m = 0;
        for (int r = 0; r < n; r++)
            if (ws->argmin[r] == j) {
                ws->rows[m] = r;
                ws->dq[m++] = call->g_q_pi ? call->g_q_pi[r] : call->g_q_pi_scalar;
            }
        if (m) critic_backward_rows(md, ws, j, m, ws->dq, ws->g_u);
    }
    /* through the squashed sample: dL/draw = g_u du~/draw + g_log_pi dlog pi/draw = dL/dmu
     * (+ the upstream dL/dmu), dL/dz = (dL/draw draw/dlog_std - g_log_pi) dlog_std/dz */
    for (int r = 0; r < n; r++) {
        const float glp = call->g_log_pi ? call->g_log_pi[r] : call->g_log_pi_scalar;
        for (int a = 0; a < p; a++) {
            const long i = (long)r * p + a;
            const float g_raw = ws->dlogpi_draw[i] * glp + ws->g_u[i] * ws->du_draw[i];
            ws->g_z[i] = (g_raw * ws->draw_dlogstd[i] - glp) * ws->dlogstd_dz[i];
            ws->g_raw[i] = call->g_mu ? g_raw + call->g_mu[i] : g_raw;
        }
    }
    actor_backward(md, ws, ws->g_raw, ws->g_z);
    sac_param *aps[2 * MAX_HIDDEN + 4] = {0};
    int nap = 0;
    for (int i = 0; i < md->n_hidden; i++) {
        aps[nap++] = (sac_param *)&md->actor_w[i];
        aps[nap++] = (sac_param *)&md->actor_b[i];
    }
    aps[nap++] = (sac_param *)&md->mean_w;
    aps[nap++] = (sac_param *)&md->mean_b;
    aps[nap++] = (sac_param *)&md->log_std_w;
    aps[nap++] = (sac_param *)&md->log_std_b;
    adam_step(aps, nap, &call->actor_adam);

    /* temperature step; log_alpha's gradient buffer says dL_alpha/dlog_alpha (0 without it) */
    if (!call->autotune_alpha) call->alpha_loss = 0.0f;
    md->log_alpha.g[0] = call->alpha_loss;
    if (call->autotune_alpha) {
        sac_param *la = (sac_param *)&md->log_alpha;
        adam_step(&la, 1, &call->alpha_adam);
    }

    /* Polyak: phi_targ <- rho phi_targ + (1 - rho) phi (torch.lerp's form for weights < 0.5) */
    const float w = 1.0f - call->polyak;
    for (int i = 0; i <= md->n_hidden; i++) {
        const sac_param *cw = &md->critic_w[i], *cb = &md->critic_b[i];
        float *tw = md->target_w[i], *tb = md->target_b[i];
        for (long e = 0; e < cw->numel; e++) tw[e] += w * (cw->p[e] - tw[e]);
        for (long e = 0; e < cb->numel; e++) tb[e] += w * (cb->p[e] - tb[e]);
    }
    return 0;
}

/* P2P-SAC's anchor after sac_forward (p2p_sac.py: anchor_loss_and_grad, advantage_gate):
 *   xi = atanh(clip(2 (u_dagger - u_low) / (u_high - u_low) - 1, -L, L))   eq. (PlannerLogit)
 *   G  = 1 while M_t = 0, else sigma((q_dagger - (q_pi - alpha log pi)) / tau_g)
 *        (without "- alpha log pi" when soft_value is 0: P2PSACConfig.gate_value "q")
 *                              eqs. (SoftValue), (PlannerAdvantage), (SigmoidGate), (CompositeGate)
 *   L_anchor = (1/B) sum_b beta G_b h_b ell_b,  ell_b = (1/p) ||mu_b - xi_b||^2  eq. (ImitationLoss)
 *   dL_anchor/dmu_b = beta G_b h_b (2/p) (mu_b - xi_b) / B  into ws->g_anchor
 * G and h are constants (the stop-gradient of Algorithm line 13); h = 0 rows carry nothing. */
static void p2p_anchor_grad(const sac_model *md, sac_workspace *ws, sac_call *call) {
    p2p_anchor *an = call->anchor;
    const int n = ws->n, p = md->act_dim, st = call->stride;
    const float limit = 1.0f - an->logit_margin, *log_pi_s = ws->log_pi2 + n;
    double loss = 0.0, gate_h = 0.0, h_sum = 0.0, ell_h = 0.0;
    for (int r = 0; r < n; r++) {
        const float h = call->planner_valid[(long)r * st];
        float gate = 1.0f;
        if (an->maturity) {
            const float value = an->soft_value ? ws->y[r] - call->alpha * log_pi_s[r]
                                               : ws->y[r]; /* y holds q_pi */
            const float m = 1.0f / (1.0f + expf(-((ws->q_dagger[r] - value) / an->gate_temperature)));
            gate = (float)(1 - an->maturity) + (float)an->maturity * m;
        }
        float ell = 0.0f;
        float *g = ws->g_anchor + (long)r * p;
        for (int a = 0; a < p; a++) {
            const float u = call->planner_action[(long)r * st + a];
            float x = 2.0f * (u - an->u_low[a]) / (an->u_high[a] - an->u_low[a]) - 1.0f;
            x = fminf(fmaxf(x, -limit), limit);
            g[a] = ws->mu_s[(long)r * p + a] - atanhf(x);
            ell += g[a] * g[a];
        }
        ell /= (float)p;
        const float w = an->beta * gate * h;
        for (int a = 0; a < p; a++) g[a] *= w * (2.0f / ((float)n * p));
        loss += (double)w * ell;
        gate_h += (double)gate * h;
        h_sum += h;
        ell_h += (double)ell * h;
    }
    const double h_div = h_sum > 1.0 ? h_sum : 1.0;
    an->anchor = (float)(loss / n);
    an->gate_mean = (float)(gate_h / h_div);
    an->valid_fraction = (float)(h_sum / n);
    an->logit_mse = (float)(ell_h / h_div);
}

/* Plain SAC: L_pi = E[alpha log pi - q_pi], dL/dlog pi = alpha / B, dL/dq_pi = -1 / B; with
 * call->anchor, P2P-SAC's L_pi = L_SAC + L_anchor (eq. TotalActorLoss): dL/dmu = the anchor's. */
int sac_update(const sac_model *md, sac_workspace *ws, sac_call *call) {
    if (call->anchor && (!call->planner_action || !call->planner_valid)) return -2;
    int rc = sac_forward(md, ws, call);
    if (rc) return rc;
    call->g_action = call->g_log_pi = call->g_q_pi = call->g_mu = NULL;
    call->g_log_pi_scalar = call->alpha / ws->n;
    call->g_q_pi_scalar = -1.0f / ws->n;
    if (call->anchor) {
        p2p_anchor_grad(md, ws, call);
        call->g_mu = ws->g_anchor;
    }
    return sac_backward(md, ws, call);
}
