/* softlayer._kernel: the layer's step, compiled, for its common path.
 *
 * Three entries, each the same arithmetic as numpy code that is its specification (tests/softlayer/
 * test_kernel.py holds the kernel to it):
 *   evaluate  the contact law with its derivatives      softlayer.contact.evaluate_contact
 *   newton    one frozen-mode Newton solve             softlayer.interface._newton_numpy
 *   advance   one BDF2 step of the layer               softlayer.dynamics.LayerIntegrator._advance_numpy
 * ``advance`` takes the step where it is on its common path (the candidates pooled, at most two active-set rounds
 * with no node leaving contact, no node outside the candidates inside the disc) and otherwise returns a status and
 * changes nothing, and the step is taken in Python. One call replaces some hundreds of numpy calls on arrays of
 * a dozen numbers.
 *
 * The dense LU is LAPACK's (scipy's own, through scipy.linalg.cython_lapack); the banded substitutions and the
 * sparse products are short loops (OpenBLAS's dtbsv calls a vector kernel per column, slow on a band of 9); the
 * energies' quadratic forms read the symmetric matrices' upper bands.
 * Units as in the Python: m, m/s, rad, N, N/m, N s/m; the penalty gains are per unit area (N/m^3, N s/m^3) and
 * times each node's tributary area [m^2].
 *
 * Storage: node arrays (m, 2) are row-major (x, y) pairs; G (2m, 2m), P and T (3, k), A (k, k), B (k, 3) are
 * row-major; the Newton matrix and its LU factors (n, n), n = 2 n_touching + k, are column-major (LAPACK).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#ifndef SOFTLAYER_KERNEL_SOURCE     /* the SHA-256 of this file, given by setup.py; empty: built some other way */
#define SOFTLAYER_KERNEL_SOURCE ""
#endif
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef void (*dgetrf_fn)(int *m, int *n, double *a, int *lda, int *ipiv, int *info);
typedef void (*dgetrs_fn)(char *trans, int *n, int *nrhs, double *a, int *lda, int *ipiv, double *b, int *ldb,
                          int *info);
typedef void (*dgbtrf_fn)(int *m, int *n, int *kl, int *ku, double *ab, int *ldab, int *ipiv, int *info);
typedef void (*dgbtrs_fn)(char *trans, int *n, int *kl, int *ku, int *nrhs, double *ab, int *ldab, int *ipiv,
                          double *b, int *ldb, int *info);
static dgetrf_fn lapack_dgetrf;
static dgetrs_fn lapack_dgetrs;
typedef void (*dpbtrf_fn)(char *uplo, int *n, int *kd, double *ab, int *ldab, int *info);
static dgbtrf_fn lapack_dgbtrf;
static dgbtrs_fn lapack_dgbtrs;
static dpbtrf_fn lapack_dpbtrf;

/* The Newton matrix's node block J_tt = I - G_tt D solved on the banded system of a window of the layer's DOFs
 * (advance, on long layers): with S the Schur complement of the step operator onto the window (banded, A's
 * bandwidth kd) and E the window DOFs of the touching nodes, G_tt = E^T S^-1 E, so J_tt d = b is
 * (S - E D E^T) y = E D b with d = b + E^T y. The k disc unknowns border it (x2 = J_tt^-1 J_tz and the k x k Schur
 * complement sz). The products with G itself go through S's Cholesky factor (g_apply), so no compliance pool is
 * needed. Set up by advance (window_schur); filled by newton at each factorisation; buffers owned by advance. */
typedef struct {
    int w, kd;                   /* window size, half-bandwidth */
    const double *S;             /* S's upper band, (w, kd + 1) C-contiguous as factor_columns */
    const int *local;            /* the window DOF of each candidate DOF (2m), -1 outside */
    double *ab;                  /* S - E D E^T in LAPACK's general band storage (3 kd + 1, w), factorised */
    int *ipiv;                   /* (w) */
    int nt, k;
    int *loc_t;                  /* the window DOF of each touching DOF (nt) */
    double *d_t;                 /* D of each touching node (nt / 2, 4), row-major 2 x 2 */
    double *x2, *sz, *jzt, *v;   /* (nt, k) column-major; (k, k) factorised; (k, nt) row-major; (w) work */
    int *sz_piv;                 /* (k) */
    const double *chol;          /* S's Cholesky factor, in S's layout: G between candidates is E^T S^-1 E */
    double *gv;                  /* (w) work of g_apply */
} Banded;

/* The problem of one call: the step's data, read-only. */
typedef struct {
    int m, k, max_iter;
    double k_n, r_n, k_t, r_t, mu_s, mu_k, radius, gain, tol;
    const double *X0, *u_free, *X_prev, *v_offset, *area, *elongation0, *pose_prev;
    const unsigned char *active0, *sliding0;
    const double *pose0, *twist0, *P, *T, *A, *b, *B, *G;
    const unsigned char *touching, *sticking;      /* the frozen modes */
    const double *slip_sign, *slip_mu;
    Banded *banded;                                /* NULL: dense LU of the Newton matrix */
} Problem;

/* The interface at one iterate: what evaluate_contact returns (derivatives only when asked). */
typedef struct {
    double *force, *normal, *tangential, *penetration, *rate, *slip_velocity, *elongation, *wrench, *spring_energy,
        *nat_sign;
    unsigned char *active, *sliding, *nat_touching, *nat_sticking, *within_bound;
    double *dfdX, *dfdV, *d_theta, *d_omega, *arm;  /* (m, 2, 2), (m, 2, 2), (m, 2), (m, 2), (m, 2) */
} Contact;

static double sign_of(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : (x == 0.0 ? 0.0 : x)); }

/* evaluate_contact at node displacements u (m, 2) and disc unknowns z (k,), under the frozen modes. */
static void evaluate(const Problem *p, const double *u, const double *z, int derivatives, Contact *c)
{
    double pose[3], twist[3];
    for (int a = 0; a < 3; a++) {
        pose[a] = p->pose0[a];
        twist[a] = p->twist0[a];
        for (int j = 0; j < p->k; j++) {
            pose[a] += p->P[a * p->k + j] * z[j];
            twist[a] += p->T[a * p->k + j] * z[j];
        }
    }
    const double cx = pose[0], cy = pose[1], theta = pose[2], vcx = twist[0], vcy = twist[1], omega = twist[2];
    const double turn = theta - p->pose_prev[2];
    double sum_fx = 0.0, sum_fy = 0.0, sum_moment = 0.0, energy_n = 0.0, energy_t = 0.0;
    for (int i = 0; i < p->m; i++) {
        const double area = p->area[i];
        const double k_n = p->k_n * area, r_n = p->r_n * area, k_t = p->k_t * area, r_t = p->r_t * area;
        const double Xx = p->X0[2 * i] + u[2 * i], Xy = p->X0[2 * i + 1] + u[2 * i + 1];
        const double Vx = p->gain * u[2 * i] + p->v_offset[2 * i];
        const double Vy = p->gain * u[2 * i + 1] + p->v_offset[2 * i + 1];
        const double rx = Xx - cx, ry = Xy - cy;
        const double dist = sqrt(rx * rx + ry * ry), inv_d = 1.0 / dist;
        const double nx = rx * inv_d, ny = ry * inv_d;
        const double wx = vcx - omega * ry - Vx, wy = vcy + omega * rx - Vy;
        const double rate = nx * wx + ny * wy, v_t = nx * wy - ny * wx;
        const double penetration = p->radius - dist;
        const double dwx = (cx - p->pose_prev[0]) - turn * ry - (Xx - p->X_prev[2 * i]);
        const double dwy = (cy - p->pose_prev[1]) + turn * rx - (Xy - p->X_prev[2 * i + 1]);
        const double was_active = p->active0[i] ? 1.0 : 0.0;
        const double slip_inc = (nx * dwy - ny * dwx) * was_active;
        const double f_lin = k_n * penetration + r_n * rate;
        const double s0 = p->elongation0[i] * was_active;
        const double f_trial = k_t * (s0 + slip_inc) + r_t * v_t;
        const int was_sliding = p->sliding0[i] && p->active0[i];
        const int nat_touch = penetration > 0.0 && f_lin > 0.0;
        const double mu = p->mu_s + (p->mu_k - p->mu_s) * (double)was_sliding;
        const int within = fabs(f_trial) <= mu * (f_lin > 0.0 ? f_lin : (f_lin == f_lin ? 0.0 : f_lin));
        c->nat_touching[i] = (unsigned char)nat_touch;
        c->nat_sticking[i] = (unsigned char)(nat_touch && within);
        c->nat_sign[i] = sign_of(f_trial);
        c->within_bound[i] = (unsigned char)within;

        const int touching = p->touching[i] != 0;
        const int stick = touching && p->sticking[i];
        const int slip = touching && !stick;
        const double tf = touching, sf = stick, lf = slip;
        const double f_n = f_lin * tf;
        const double mu_sign = p->slip_mu[i] * p->slip_sign[i] * lf;
        const double f_t = f_trial * sf + p->slip_mu[i] * f_n * p->slip_sign[i] * lf;
        const double elongation = (s0 + slip_inc) * sf + f_t * (lf / k_t);
        const double fx = f_n * nx - f_t * ny, fy = f_n * ny + f_t * nx;
        c->force[2 * i] = fx;
        c->force[2 * i + 1] = fy;
        c->normal[i] = f_n;
        c->tangential[i] = f_t;
        c->penetration[i] = penetration * tf;
        c->rate[i] = rate;
        c->slip_velocity[i] = v_t;
        c->active[i] = (unsigned char)touching;
        c->sliding[i] = (unsigned char)slip;
        c->elongation[i] = elongation;
        sum_fx += fx;
        sum_fy += fy;
        sum_moment += rx * fy - ry * fx;
        energy_n += k_n * (penetration * tf) * (penetration * tf);
        energy_t += k_t * elongation * elongation;
        if (!derivatives)
            continue;

        /* gradients of F_N and F_t wrt r (w, Delta w held), w and Delta w (see evaluate_contact) */
        const double kr = r_n * v_t * inv_d;
        const double gnr_x = (-k_n * nx - kr * ny) * tf, gnr_y = (-k_n * ny + kr * nx) * tf;
        const double gnw_x = r_n * nx * tf, gnw_y = r_n * ny * tf;
        const double c_stick = -(k_t * (nx * dwx + ny * dwy) * was_active + r_t * rate) * inv_d * sf;
        const double gtr_x = -c_stick * ny + mu_sign * gnr_x, gtr_y = c_stick * nx + mu_sign * gnr_y;
        const double rt = r_t * sf, kt = k_t * sf;
        const double gtw_x = -rt * ny + mu_sign * gnw_x, gtw_y = rt * nx + mu_sign * gnw_y;
        const double gtd_x = -kt * ny * was_active, gtd_y = kt * nx * was_active;
        const double ga = f_n * inv_d, gb = f_t * inv_d;
        const double r00 = nx * gnr_x - ny * gtr_x + ga * ny * ny + gb * nx * ny;
        const double r01 = nx * gnr_y - ny * gtr_y - (ga * ny + gb * nx) * nx;
        const double r10 = ny * gnr_x + nx * gtr_x - (ga * nx - gb * ny) * ny;
        const double r11 = ny * gnr_y + nx * gtr_y + ga * nx * nx - gb * ny * nx;
        const double w00 = nx * gnw_x - ny * gtw_x, w01 = nx * gnw_y - ny * gtw_y;
        const double w10 = ny * gnw_x + nx * gtw_x, w11 = ny * gnw_y + nx * gtw_y;
        const double d00 = -ny * gtd_x, d01 = -ny * gtd_y, d10 = nx * gtd_x, d11 = nx * gtd_y;
        double *dX = c->dfdX + 4 * i, *dV = c->dfdV + 4 * i;
        dX[0] = r00 + omega * w01 + turn * d01 - d00;
        dX[1] = r01 - omega * w00 - turn * d00 - d01;
        dX[2] = r10 + omega * w11 + turn * d11 - d10;
        dX[3] = r11 - omega * w10 - turn * d10 - d11;
        dV[0] = -w00;
        dV[1] = -w01;
        dV[2] = -w10;
        dV[3] = -w11;
        const double jrx = -ry, jry = rx;           /* J r = z x r, the lever */
        c->d_theta[2 * i] = d00 * jrx + d01 * jry;
        c->d_theta[2 * i + 1] = d10 * jrx + d11 * jry;
        c->d_omega[2 * i] = w00 * jrx + w01 * jry;
        c->d_omega[2 * i + 1] = w10 * jrx + w11 * jry;
        c->arm[2 * i] = jrx;
        c->arm[2 * i + 1] = jry;
    }
    c->wrench[0] = -sum_fx;
    c->wrench[1] = -sum_fy;
    c->wrench[2] = -sum_moment;
    *c->spring_energy = 0.5 * energy_n + 0.5 * energy_t;
}

/* a . b over n entries, in four interleaved sums (so that the additions do not wait on one another) */
static double dot(const double *a, const double *b, int n)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = 0;
    for (; i + 3 < n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; i++)
        s0 += a[i] * b[i];
    return (s0 + s1) + (s2 + s3);
}

static void banded_substitute(int n, int kd, const double *f, double *x, int start, int lo);

/* J_tt^-1 b in place (b: the nt touching DOFs), through the factorised window system (see Banded) */
static void banded_node_solve(Banded *bd, double *b)
{
    const int w = bd->w, nt = bd->nt;
    double *v = bd->v;
    memset(v, 0, sizeof(double) * (size_t)w);
    for (int q = 0; q < nt; q += 2) {                  /* E D b */
        const double *D = bd->d_t + 2 * q;
        v[bd->loc_t[q]] += D[0] * b[q] + D[1] * b[q + 1];
        v[bd->loc_t[q + 1]] += D[2] * b[q] + D[3] * b[q + 1];
    }
    int n = w, kl = bd->kd, ku = bd->kd, one = 1, ldab = 3 * bd->kd + 1, info = 0;
    char trans = 'N';
    lapack_dgbtrs(&trans, &n, &kl, &ku, &one, bd->ab, &ldab, bd->ipiv, v, &n, &info);
    for (int q = 0; q < nt; q++)                       /* d = b + E^T y */
        b[q] += v[bd->loc_t[q]];
}

/* G x for x on the candidate DOFs ``from`` (count of them): bd->gv = S^-1 E x on the window, so that (G x) at a
 * candidate DOF d is bd->gv[bd->local[d]] (the compliance between candidates, without the pool) */
static void g_apply(const Banded *bd, const int *from, int count, const double *x)
{
    double *v = bd->gv;
    memset(v, 0, sizeof(double) * (size_t)bd->w);
    int start = bd->w;
    for (int i = 0; i < count; i++) {
        const int l = bd->local[from[i]];
        v[l] += x[i];
        start = l < start ? l : start;
    }
    banded_substitute(bd->w, bd->kd, bd->chol, v, start < bd->w ? start : 0, 0);
}

/* The whole Newton system J x = rhs (nt + k) in place: the node block through the window, the disc unknowns by
 * their k x k Schur complement */
static void banded_solve_full(Banded *bd, double *x)
{
    const int nt = bd->nt, k = bd->k;
    banded_node_solve(bd, x);                          /* x1 = J_tt^-1 b_t */
    if (!k)
        return;
    double dz[8];                                      /* k <= 8 (checked where the window is set up) */
    for (int e = 0; e < k; e++)
        dz[e] = x[nt + e] - dot(bd->jzt + (size_t)e * nt, x, nt);
    int kk = k, one = 1, info = 0;
    char trans = 'N';
    lapack_dgetrs(&trans, &kk, &one, bd->sz, &kk, bd->sz_piv, dz, &kk, &info);
    for (int e = 0; e < k; e++)
        x[nt + e] = dz[e];
    for (int j = 0; j < k; j++)                        /* x_t = x1 - x2 dz */
        for (int q = 0; q < nt; q++)
            x[q] -= bd->x2[(size_t)j * nt + q] * dz[j];
}

/* Factorise the Newton matrix on the window: S - E D E^T from S and the touching nodes' D blocks (d_u, (m, 4)),
 * then the disc border from the dense matrix jac (n, n) column-major (its columns and rows nt..). Returns 0, or 2
 * where a factor is singular. */
static int banded_factor(Banded *bd, const int *dofs_t, int nt, int k, const double *d_u, const double *jac, int n)
{
    const int w = bd->w, kd = bd->kd, ld = kd + 1, ldab = 3 * kd + 1;
    bd->nt = nt;
    bd->k = k;
    for (int q = 0; q < nt; q++)
        bd->loc_t[q] = bd->local[dofs_t[q]];
    for (int q = 0; q < nt; q += 2)
        memcpy(bd->d_t + 2 * q, d_u + 4 * (dofs_t[q] / 2), 4 * sizeof(double));
    memset(bd->ab, 0, sizeof(double) * (size_t)ldab * w);
    for (int j = 0; j < w; j++) {                      /* S, symmetric, into LAPACK's general band storage */
        const int lo = j - kd > 0 ? j - kd : 0, hi = j + kd < w - 1 ? j + kd : w - 1;
        double *col = bd->ab + (size_t)j * ldab + 2 * kd - j;         /* col[i] = B[i, j] */
        for (int i = lo; i <= j; i++)
            col[i] = bd->S[(size_t)j * ld + kd + i - j];
        for (int i = j + 1; i <= hi; i++)
            col[i] = bd->S[(size_t)i * ld + kd + j - i];
    }
    for (int q = 0; q < nt; q += 2) {                  /* minus E D E^T */
        const double *D = bd->d_t + 2 * q;
        for (int a = 0; a < 2; a++)
            for (int b = 0; b < 2; b++) {
                const int i = bd->loc_t[q + a], j = bd->loc_t[q + b];
                bd->ab[(size_t)j * ldab + 2 * kd + i - j] -= D[2 * a + b];
            }
    }
    int ww = w, kl = kd, ku = kd, lda = ldab, info = 0;
    lapack_dgbtrf(&ww, &ww, &kl, &ku, bd->ab, &lda, bd->ipiv, &info);
    if (info != 0)
        return 2;
    if (!k)
        return 0;
    for (int j = 0; j < k; j++) {                      /* x2 = J_tt^-1 J_tz */
        memcpy(bd->x2 + (size_t)j * nt, jac + (size_t)(nt + j) * n, sizeof(double) * (size_t)nt);
        banded_node_solve(bd, bd->x2 + (size_t)j * nt);
    }
    for (int e = 0; e < k; e++)
        for (int q = 0; q < nt; q++)
            bd->jzt[(size_t)e * nt + q] = jac[nt + e + (size_t)q * n];
    for (int j = 0; j < k; j++)                        /* sz = J_zz - J_zt x2, column-major */
        for (int e = 0; e < k; e++)
            bd->sz[e + j * k] = jac[nt + e + (size_t)(nt + j) * n]
                                - dot(bd->jzt + (size_t)e * nt, bd->x2 + (size_t)j * nt, nt);
    int kk = k;
    lapack_dgetrf(&kk, &kk, bd->sz, &kk, bd->sz_piv, &info);
    return info != 0 ? 2 : 0;
}

/* d force / dz (2m, k), row-major, for the disc's pose0 + P z and twist0 + T z, the nodes held
 * (ContactResult.force_jacobian) */
static void force_jacobian_z(const Problem *p, const Contact *c, double *d_z)
{
    const int m = p->m, k = p->k;
    for (int i = 0; i < m; i++)
        for (int a = 0; a < 2; a++)
            for (int j = 0; j < k; j++) {
                const double *dX = c->dfdX + 4 * i + 2 * a, *dV = c->dfdV + 4 * i + 2 * a;
                d_z[(2 * i + a) * k + j] = -(dX[0] * p->P[j] + dX[1] * p->P[k + j])
                                           - (dV[0] * p->T[j] + dV[1] * p->T[k + j])
                                           + c->d_theta[2 * i + a] * p->P[2 * k + j]
                                           + c->d_omega[2 * i + a] * p->T[2 * k + j];
            }
}

/* The disc equations at an evaluation (interface._disc_rows): their residual r_z = A z + b + B W (k,) and their
 * Newton rows over the nd node DOFs ``dofs`` and z, rows (k, nd + k) row-major: B dW/du, then A + B dW/dz.
 * d_u (m, 2, 2): d force_i / d u_i; d_z (2m, k): force_jacobian_z; dW_du (3 nd), dW_dz (3 k): work space. */
static void disc_rows(const Problem *p, const Contact *c, const double *z, const double *d_u, const double *d_z,
                      const int *dofs, int nd, double *dW_du, double *dW_dz, double *r_z, double *rows)
{
    const int m = p->m, k = p->k, n = nd + k;
    const double *f = c->force;
    for (int q = 0; q < nd; q++) {             /* d wrench / du over the DOFs (3, nd) */
        const int node = dofs[q] / 2, col = dofs[q] % 2;
        const double *D = d_u + 4 * node, *arm = c->arm + 2 * node;
        const double lever = col == 0 ? f[2 * node + 1] : -f[2 * node];
        dW_du[q] = -D[col];
        dW_du[nd + q] = -D[2 + col];
        dW_du[2 * nd + q] = -(lever + arm[0] * D[col] + arm[1] * D[2 + col]);
    }
    double lever_x = 0.0, lever_y = 0.0;
    for (int i = 0; i < m; i++) {
        lever_x += f[2 * i + 1];
        lever_y += -f[2 * i];
    }
    for (int j = 0; j < k; j++) {              /* d wrench / dz (3, k) */
        double sx = 0.0, sy = 0.0, moment = 0.0;
        for (int i = 0; i < m; i++) {
            const double dzx = d_z[(2 * i) * k + j], dzy = d_z[(2 * i + 1) * k + j];
            sx += dzx;
            sy += dzy;
            moment += c->arm[2 * i] * dzx + c->arm[2 * i + 1] * dzy;
        }
        moment -= lever_x * p->P[j] + lever_y * p->P[k + j];
        dW_dz[j] = -sx;
        dW_dz[k + j] = -sy;
        dW_dz[2 * k + j] = -moment;
    }
    for (int e = 0; e < k; e++) {
        const double *Be = p->B + 3 * e;
        double r = p->b[e] + Be[0] * c->wrench[0] + Be[1] * c->wrench[1] + Be[2] * c->wrench[2];
        for (int j = 0; j < k; j++)
            r += p->A[e * k + j] * z[j];
        r_z[e] = r;
        for (int q = 0; q < nd; q++)
            rows[e * n + q] = Be[0] * dW_du[q] + Be[1] * dW_du[nd + q] + Be[2] * dW_du[2 * nd + q];
        for (int j = 0; j < k; j++)
            rows[e * n + nd + j] = p->A[e * k + j] + Be[0] * dW_dz[j] + Be[1] * dW_dz[k + j]
                                   + Be[2] * dW_dz[2 * k + j];
    }
}

/* Work space of one Newton solve, one allocation: the compliance between the touching DOFs G_tt (nt, nt) and
 * from them to the others G_nt (nn, nt), row-major, gathered once so that the iterations read them in order. */
typedef struct {
    int *dofs_t, *dofs_n, *piv;
    double *G_tt, *G_nt, *f_t, *d_u, *d_z, *d_zt, *dW_du_t, *dW_dz, *jac, *rhs, *step_u, *d_f;
    void *block;
} Work;

static int work_alloc(Work *w, int m, int k, int nt, int nn, int dense_g)
{
    const size_t n = (size_t)nt + k;
    const size_t ints = 4 * (size_t)m + n + 4;
    const size_t g_size = dense_g ? (size_t)nt * nt + (size_t)nn * nt : 2 * (size_t)m;   /* G_tt, G_nt or G f */
    const size_t dbls = g_size + nt + 4 * (size_t)m + 2 * (size_t)m * k
                        + (size_t)nt * k + 3 * n + 3 * (size_t)k + n * n + n + 4 * (size_t)m + 16;
    w->block = malloc(ints * sizeof(int) + dbls * sizeof(double));
    if (!w->block)
        return -1;
    double *d = (double *)w->block;
    w->G_tt = d;            d += dense_g ? (size_t)nt * nt : 2 * (size_t)m;   /* banded: G f_t at every DOF */
    w->G_nt = d;            d += dense_g ? (size_t)nn * nt : 0;
    w->f_t = d;             d += nt + 1;
    w->d_u = d;             d += 4 * (size_t)m;
    w->d_z = d;             d += 2 * (size_t)m * k + 1;
    w->d_zt = d;            d += (size_t)nt * k + 1;
    w->dW_du_t = d;         d += 3 * n;
    w->dW_dz = d;           d += 3 * (size_t)k + 1;
    w->jac = d;             d += n * n + 1;
    w->rhs = d;             d += n + 1;
    w->step_u = d;          d += 2 * (size_t)m + 1;
    w->d_f = d;             d += 2 * (size_t)m + 1;
    int *i = (int *)d;
    w->dofs_t = i;          i += 2 * m + 1;
    w->dofs_n = i;          i += 2 * m + 1;
    w->piv = i;
    return 0;
}

/* The frozen-mode Newton solve (softlayer.interface._newton). Outputs: u, z updated in place; the interface at
 * the last evaluation in c; *iterations; the last Newton matrix (column-major LU factors, 0-based pivots, and
 * its disc rows z_rows (k, n) and columns z_cols (n, k) before factorisation) when *have_linear.
 * The compliance G is symmetric (it is E^T A^-1 E): its rows serve as columns where the Newton matrix needs them.
 * Returns 0 converged, 1 not converged in max_iter, 2 singular Newton matrix, -1 out of memory. */
static int newton(const Problem *p, double *u, double *z, Contact *c, int *iterations, int *have_linear,
                  double *lu, int *piv_out, double *z_rows, double *z_cols)
{
    const int m = p->m, k = p->k, m2 = 2 * m;
    int nt = 0;
    Work w;
    for (int i = 0; i < m; i++)
        nt += p->touching[i] ? 2 : 0;
    const int nn = m2 - nt, n = nt + k;
    const Banded *bd = p->banded;                    /* where given, G through the window, not the pool */
    if (work_alloc(&w, m, k, nt, nn, !bd) != 0)
        return -1;
    for (int i = 0, a = 0, b = 0; i < m; i++) {
        int *dofs = p->touching[i] ? w.dofs_t + a : w.dofs_n + b;
        dofs[0] = 2 * i;
        dofs[1] = 2 * i + 1;
        if (p->touching[i]) a += 2; else b += 2;
    }
    for (int r = 0; r < nt && !bd; r++) {
        const double *g = p->G + (size_t)w.dofs_t[r] * m2;
        for (int q = 0; q < nt; q++)
            w.G_tt[(size_t)r * nt + q] = g[w.dofs_t[q]];
    }
    for (int r = 0; r < nn && !bd; r++) {
        const double *g = p->G + (size_t)w.dofs_n[r] * m2;
        for (int q = 0; q < nt; q++)
            w.G_nt[(size_t)r * nt + q] = g[w.dofs_t[q]];
    }
    *have_linear = 0;
    int final = 0, status = 1;
    double size_prev = -1.0;
    for (int iteration = 1; iteration <= p->max_iter; iteration++) {
        evaluate(p, u, z, !final, c);
        *iterations = iteration;
        if (final) { status = 0; break; }
        const double *f = c->force;
        for (int i = 0; i < m; i++)
            for (int e = 0; e < 4; e++)
                w.d_u[4 * i + e] = c->dfdX[4 * i + e] + p->gain * c->dfdV[4 * i + e];
        for (int q = 0; q < nt; q++)
            w.f_t[q] = f[w.dofs_t[q]];
        /* r_t = u_t - u_free_t - G_tt f_t (banded: G f_t at every candidate DOF kept in G_tt, for r_n too) */
        if (bd) {
            g_apply(bd, w.dofs_t, nt, w.f_t);
            for (int e = 0; e < m2; e++)
                w.G_tt[e] = bd->gv[bd->local[e]];
        }
        for (int r = 0; r < nt; r++) {
            const double s = bd ? w.G_tt[w.dofs_t[r]] : dot(w.G_tt + (size_t)r * nt, w.f_t, nt);
            w.rhs[r] = -(u[w.dofs_t[r]] - p->u_free[w.dofs_t[r]] - s);
        }
        /* the node block I - G_tt D of the Newton matrix, column by column (column-major): columns 2j, 2j + 1
         * of node j take rows 2j, 2j + 1 of G_tt (its columns, G being symmetric) times D_j; not needed where the
         * Newton steps are solved on the window (Banded) */
        for (int q = 0; q < nt && !p->banded; q += 2) {
            const int node = w.dofs_t[q] / 2;
            const double *D = w.d_u + 4 * node, *g0 = w.G_tt + (size_t)q * nt, *g1 = g0 + nt;
            double *col0 = w.jac + (size_t)q * n, *col1 = col0 + n;
            for (int r = 0; r < nt; r++) {
                col0[r] = -(g0[r] * D[0] + g1[r] * D[2]);
                col1[r] = -(g0[r] * D[1] + g1[r] * D[3]);
            }
            col0[q] += 1.0;
            col1[q + 1] += 1.0;
        }
        if (k) {
            force_jacobian_z(p, c, w.d_z);
            for (int q = 0; q < nt; q++)
                for (int j = 0; j < k; j++)
                    w.d_zt[q * k + j] = w.d_z[w.dofs_t[q] * k + j];
            /* the disc rows (into z_rows, as they are kept) and their residual */
            disc_rows(p, c, z, w.d_u, w.d_z, w.dofs_t, nt, w.dW_du_t, w.dW_dz, w.rhs + nt, z_rows);
            for (int e = 0; e < k; e++) {
                w.rhs[nt + e] = -w.rhs[nt + e];
                for (int col = 0; col < n; col++)
                    w.jac[nt + e + (size_t)col * n] = z_rows[e * n + col];
            }
            /* the node rows' disc columns: -G_tt d_z over the touching DOFs, a column of d_z at a time */
            for (int j = 0; j < k; j++) {
                for (int q = 0; q < nt; q++)
                    w.d_f[q] = w.d_zt[q * k + j];
                double *col = w.jac + (size_t)(nt + j) * n;
                if (bd)
                    g_apply(bd, w.dofs_t, nt, w.d_f);
                for (int r = 0; r < nt; r++)
                    col[r] = bd ? -bd->gv[bd->local[w.dofs_t[r]]] : -dot(w.G_tt + (size_t)r * nt, w.d_f, nt);
            }
        }
        double *delta = w.rhs;
        if (n > 0) {
            for (int row = 0; row < n; row++)
                for (int j = 0; j < k; j++)
                    z_cols[row * k + j] = w.jac[row + (size_t)(nt + j) * n];
            if (p->banded && nt > 0) {                  /* on the window's banded system (see Banded) */
                if (banded_factor(p->banded, w.dofs_t, nt, k, w.d_u, w.jac, n) != 0) { status = 2; break; }
                banded_solve_full(p->banded, delta);
            } else {
                memcpy(lu, w.jac, sizeof(double) * (size_t)n * n);
                int info = 0, one = 1, nn_ = n;
                char trans = 'N';
                lapack_dgetrf(&nn_, &nn_, lu, &nn_, w.piv, &info);
                if (info != 0) { status = 2; break; }
                lapack_dgetrs(&trans, &nn_, &one, lu, &nn_, w.piv, delta, &nn_, &info);
                for (int e = 0; e < n; e++)
                    piv_out[e] = w.piv[e] - 1;
            }
            *have_linear = 1;
        }
        /* the linearised force change on the touching nodes, then the step of every node */
        for (int q = 0; q < nt; q += 2) {
            const int node = w.dofs_t[q] / 2;
            const double *D = w.d_u + 4 * node;
            w.d_f[q] = D[0] * delta[q] + D[1] * delta[q + 1];
            w.d_f[q + 1] = D[2] * delta[q] + D[3] * delta[q + 1];
            for (int j = 0; j < k; j++) {
                w.d_f[q] += w.d_zt[q * k + j] * delta[nt + j];
                w.d_f[q + 1] += w.d_zt[(q + 1) * k + j] * delta[nt + j];
            }
        }
        for (int q = 0; q < nt; q++)
            w.step_u[w.dofs_t[q]] = delta[q];
        if (bd && nn)
            g_apply(bd, w.dofs_t, nt, w.d_f);
        for (int r = 0; r < nn; r++) {
            const double *g = w.G_nt + (size_t)r * nt;
            const double s = bd ? bd->gv[bd->local[w.dofs_n[r]]] : dot(g, w.d_f, nt);
            const double fs = bd ? w.G_tt[w.dofs_n[r]] : dot(g, w.f_t, nt);
            const double r_n = u[w.dofs_n[r]] - p->u_free[w.dofs_n[r]] - fs;
            w.step_u[w.dofs_n[r]] = s - r_n;
        }
        double size = 0.0;
        int nan = 0;
        for (int i = 0; i < m2; i++) {
            u[i] += w.step_u[i];
            const double a = fabs(w.step_u[i]);
            if (a != a) nan = 1; else if (a > size) size = a;
        }
        for (int j = 0; j < k; j++) {
            z[j] += delta[nt + j];
            const double a = fabs(delta[nt + j]);
            if (a != a) nan = 1; else if (a > size) size = a;
        }
        if (nan)
            size = NAN;
        /* Newton's error after a step of this size is about size^2 / (length scale of the nonlinearity) */
        const double scale = size_prev >= 0.0 && size_prev < p->radius ? size_prev : p->radius;   /* -1: none */
        final = size < p->tol || size * size / scale < p->tol;
        size_prev = size;
    }
    free(w.block);
    return status;
}

/* The modes by the laws that differ from the frozen ones (interface._changed): changed (m); returns whether any. */
static int modes_changed(const Problem *p, const Contact *c, unsigned char *changed)
{
    int any = 0;
    for (int i = 0; i < p->m; i++) {
        const int slipping = c->nat_touching[i] && !c->nat_sticking[i];
        changed[i] = (unsigned char)((c->nat_touching[i] != (p->touching[i] != 0))
                                     || (c->nat_sticking[i] != (p->sticking[i] != 0))
                                     || (slipping && c->nat_sign[i] != p->slip_sign[i]));
        any |= changed[i];
    }
    return any;
}

/* The interface arrays of m nodes, derivatives included, in one allocation (Contact.force is its start). */
static int contact_alloc(Contact *c, int m)
{
    double *d = malloc(sizeof(double) * (25 * (size_t)m + 8) + 5 * (size_t)m + 8);
    if (!d)
        return -1;
    c->force = d;           d += 2 * (size_t)m;
    c->normal = d;          d += m;
    c->tangential = d;      d += m;
    c->penetration = d;     d += m;
    c->rate = d;            d += m;
    c->slip_velocity = d;   d += m;
    c->elongation = d;      d += m;
    c->nat_sign = d;        d += m;
    c->dfdX = d;            d += 4 * (size_t)m;
    c->dfdV = d;            d += 4 * (size_t)m;
    c->d_theta = d;         d += 2 * (size_t)m;
    c->d_omega = d;         d += 2 * (size_t)m;
    c->arm = d;             d += 2 * (size_t)m;
    c->wrench = d;          d += 3;
    c->spring_energy = d;   d += 1;
    unsigned char *b = (unsigned char *)(d + 4);
    c->active = b;          b += m;
    c->sliding = b;         b += m;
    c->nat_touching = b;    b += m;
    c->nat_sticking = b;    b += m;
    c->within_bound = b;
    return 0;
}

/* The last factorised Newton matrix of a frozen-mode solve (interface._Linear): LU factors (n, n) column-major and
 * LAPACK's 1-based pivots, over the nt DOFs of the touching nodes and the k disc unknowns; its disc rows (k, n) and
 * columns (n, k), row-major. */
typedef struct {
    const double *lu;
    int *piv;
    int nt, n;
    const double *z_rows, *z_cols;
    Banded *banded;      /* where the last factorisation was on the window's banded system: lu unused */
} Linear;

static void lu_solve(const Linear *lin, double *rhs, int columns)      /* rhs (n, columns) column-major */
{
    int n = lin->n, info = 0;
    char trans = 'N';
    if (lin->banded) {
        for (int col = 0; col < columns; col++)
            banded_solve_full(lin->banded, rhs + (size_t)col * n);
        return;
    }
    lapack_dgetrs(&trans, &n, &columns, (double *)lin->lu, &n, lin->piv, rhs, &n, &info);
}

/* Work of predict_release's sub-solves (A_ss x = rhs, A_ss = J with the rows and columns of R removed). */
typedef struct {
    const Linear *lin;
    const int *s_idx, *r_idx;
    int n_s, n_r;
    const double *b_cols;        /* J^-1 e_j in column j of (n, n), column-major */
    double *b_rr;                /* B_rr's LU factors (n_r, n_r) */
    int *b_piv;
    double *padded, *tmp;        /* (n, columns), (n_r, columns) */
} SubSolve;

/* out (n_s, columns) = A_ss^-1 rhs (n_s, columns), both column-major: through J's factors,
 * A_ss^-1 = B_ss - B_sr B_rr^-1 B_rs with B = J^-1 */
static void solve_sub(const SubSolve *w, const double *rhs, int columns, double *out)
{
    const int n = w->lin->n, n_s = w->n_s, n_r = w->n_r;
    memset(w->padded, 0, sizeof(double) * (size_t)n * columns);
    for (int col = 0; col < columns; col++)
        for (int a = 0; a < n_s; a++)
            w->padded[(size_t)col * n + w->s_idx[a]] = rhs[(size_t)col * n_s + a];
    lu_solve(w->lin, w->padded, columns);
    if (n_r) {
        for (int col = 0; col < columns; col++)
            for (int b = 0; b < n_r; b++)
                w->tmp[(size_t)col * n_r + b] = w->padded[(size_t)col * n + w->r_idx[b]];
        int nr = n_r, info = 0;
        char trans = 'N';
        lapack_dgetrs(&trans, &nr, &columns, w->b_rr, &nr, w->b_piv, w->tmp, &nr, &info);
    }
    for (int col = 0; col < columns; col++)
        for (int a = 0; a < n_s; a++) {
            double v = w->padded[(size_t)col * n + w->s_idx[a]];
            for (int b = 0; b < n_r; b++)
                v -= w->b_cols[(size_t)w->r_idx[b] * n + w->s_idx[a]] * w->tmp[(size_t)col * n_r + b];
            out[(size_t)col * n_s + a] = v;
        }
}

/* Solve a small dense system in place (LAPACK getrf/getrs): a (n, n) column-major, x (n,). Returns 0, or 1 where
 * a is singular (numpy's LinAlgError). */
static int dense_solve(double *a, int n, double *x, int *piv)
{
    int info = 0, one = 1, nn = n;
    char trans = 'N';
    lapack_dgetrf(&nn, &nn, a, &nn, piv, &info);
    if (info != 0)
        return 1;
    lapack_dgetrs(&trans, &nn, &one, a, &nn, piv, x, &nn, &info);
    return 0;
}

/* softlayer.interface._predict_release: the nodes, besides ``release``, that the linearised interface puts in
 * tension once those are released, into ``added`` (m). p holds the converged round's frozen modes, u and z its
 * iterate, lin its factorised Newton matrix. Returns 0, or -1 out of memory. */
static int predict_release(const Problem *p, const double *u, const double *z, const Linear *lin,
                           const unsigned char *release, unsigned char *added)
{
    const int m = p->m, k = p->k, nt = lin->nt, n = lin->n, m2 = 2 * m;
    Contact c;
    if (contact_alloc(&c, m) != 0)
        return -1;
    const size_t nn = (size_t)n * n;
    const size_t dbls = 2 * nn + (size_t)n * (4 * k + 4) + 2 * (size_t)m2 * (k + 4) + 8 * (size_t)(n + k + 2) * (k + 1)
                        + 3 * (size_t)m + 16 + 12 * (size_t)k * k + 2 * (size_t)m2;
    double *d = malloc(sizeof(double) * dbls);
    int *ints = malloc(sizeof(int) * (6 * (size_t)n + 4 * (size_t)m + 16));
    unsigned char *flags = malloc(5 * (size_t)m + (size_t)n + 8);
    if (!d || !ints || !flags) {
        free(d); free(ints); free(flags); free(c.force);
        return -1;
    }
    double *b_cols = d, *b_rr = b_cols + nn, *padded = b_rr + nn, *tmp = padded + (size_t)n * (2 * k + 1),
           *normal = tmp + (size_t)n * (2 * k + 1) + 1, *d_u = normal + m2, *d_z = d_u + 2 * (size_t)m2,
           *rhs = d_z + (size_t)m2 * k + 1, *x = rhs + n + k + 1, *z_cols = x + n + k + 1,
           *delta_rows = z_cols + (size_t)(n + k) * k + 1, *delta_cols = delta_rows + (size_t)k * (n + k) + 1,
           *left = delta_cols + (size_t)(n + k) * k + 1, *a_left = left + (size_t)(n + k) * 2 * k + 1,
           *small = a_left + (size_t)(n + k) * 2 * k + 1, *rx = small + 4 * (size_t)k * k + 1,
           *dW_du = rx + 2 * k + 1, *dW_dz = dW_du + 3 * (size_t)m2 + 1, *r_z = dW_dz + 3 * k + 1,
           *rows = r_z + k + 1, *f_normal = rows + (size_t)k * (m2 + k) + 1;
    int *nodes_s = ints, *dofs_keep = nodes_s + m + 1, *s_idx = dofs_keep + m2 + 1, *r_idx = s_idx + n + 1,
        *b_piv = r_idx + n + 1, *small_piv = b_piv + n + 1;
    unsigned char *released = flags, *keep = released + m, *t_touch = keep + m, *t_stick = t_touch + m,
                  *tension = t_stick + m, *have = tension + m;
    memset(have, 0, (size_t)n);
    int n_s_nodes = 0;
    for (int i = 0; i < m; i++) {
        released[i] = release[i];
        if (p->touching[i])
            nodes_s[n_s_nodes++] = i;
    }
    double pose[3];
    for (int a = 0; a < 3; a++) {
        pose[a] = p->pose0[a];
        for (int j = 0; j < k; j++)
            pose[a] += p->P[a * k + j] * z[j];
    }
    for (int i = 0; i < m; i++) {
        const double rx_ = p->X0[2 * i] + u[2 * i] - pose[0], ry_ = p->X0[2 * i + 1] + u[2 * i + 1] - pose[1];
        const double len = hypot(rx_, ry_);
        normal[2 * i] = rx_ / len;
        normal[2 * i + 1] = ry_ / len;
    }
    Problem trial = *p;
    trial.touching = t_touch;
    trial.sticking = t_stick;
    for (;;) {
        int any_keep = 0, n_keep = 0;
        for (int i = 0; i < m; i++) {
            t_touch[i] = p->touching[i] && !released[i];
            t_stick[i] = p->sticking[i] && !released[i];
            keep[i] = t_touch[i];
            any_keep |= keep[i];
            if (keep[i]) {
                dofs_keep[n_keep++] = 2 * i;
                dofs_keep[n_keep++] = 2 * i + 1;
            }
        }
        if (!any_keep && k == 0)
            break;
        evaluate(&trial, u, z, 1, &c);
        const double *f = c.force;
        const Banded *bd = p->banded;                   /* where given, G through the window */
        if (bd) {
            for (int b = 0; b < n_keep; b++)
                f_normal[b] = f[dofs_keep[b]];           /* (f_normal: work space until the end of the pass) */
            g_apply(bd, dofs_keep, n_keep, f_normal);
        }
        for (int a = 0; a < n_keep; a++) {               /* r_u = u - u_free - G f over the kept DOFs */
            double s = 0.0;
            if (bd) {
                s = bd->gv[bd->local[dofs_keep[a]]];
            } else {
                const double *g = p->G + (size_t)dofs_keep[a] * m2;
                for (int b = 0; b < n_keep; b++)
                    s += g[dofs_keep[b]] * f[dofs_keep[b]];
            }
            rhs[a] = -(u[dofs_keep[a]] - p->u_free[dofs_keep[a]] - s);
        }
        for (int i = 0; i < m; i++)
            for (int e = 0; e < 4; e++)
                d_u[4 * i + e] = c.dfdX[4 * i + e] + p->gain * c.dfdV[4 * i + e];
        int n_s = 0, n_r = 0;                            /* S' (kept) and R among J's DOFs */
        for (int q = 0; q < nt; q++) {
            if (keep[nodes_s[q / 2]]) s_idx[n_s++] = q;
            else r_idx[n_r++] = q;
        }
        for (int j = 0; j < k; j++)
            s_idx[n_s++] = nt + j;
        if (k) {
            force_jacobian_z(p, &c, d_z);
            disc_rows(p, &c, z, d_u, d_z, dofs_keep, n_keep, dW_du, dW_dz, r_z, rows);
            for (int e = 0; e < k; e++) {
                rhs[n_keep + e] = -r_z[e];
                for (int a = 0; a < n_s; a++)            /* the new disc rows minus J's */
                    delta_rows[e * n_s + a] = rows[e * (n_keep + k) + a] - lin->z_rows[e * n + s_idx[a]];
            }
            for (int j = 0; j < k && bd; j++) {          /* the node rows' new disc columns -G d_z, minus J's */
                for (int b = 0; b < n_keep; b++)
                    f_normal[b] = d_z[dofs_keep[b] * k + j];
                g_apply(bd, dofs_keep, n_keep, f_normal);
                for (int a = 0; a < n_keep; a++)
                    z_cols[a * k + j] = -bd->gv[bd->local[dofs_keep[a]]] - lin->z_cols[s_idx[a] * k + j];
            }
            for (int a = 0; a < n_keep && !bd; a++) {
                const double *g = p->G + (size_t)dofs_keep[a] * m2;
                for (int j = 0; j < k; j++) {
                    double s = 0.0;
                    for (int b = 0; b < n_keep; b++)
                        s += g[dofs_keep[b]] * d_z[dofs_keep[b] * k + j];
                    z_cols[a * k + j] = -s - lin->z_cols[s_idx[a] * k + j];
                }
            }
            for (int j = 0; j < k; j++)                  /* delta_cols (n_s, k), column-major */
                for (int a = 0; a < n_s; a++)
                    delta_cols[(size_t)j * n_s + a] = a < n_keep ? z_cols[a * k + j] : 0.0;
        }
        for (int b = 0; b < n_r; b++)                    /* J^-1 e_j for the DOFs j of R, once each */
            if (!have[r_idx[b]]) {
                double *col = b_cols + (size_t)r_idx[b] * n;
                memset(col, 0, sizeof(double) * (size_t)n);
                col[r_idx[b]] = 1.0;
                lu_solve(lin, col, 1);
                have[r_idx[b]] = 1;
            }
        for (int b = 0; b < n_r; b++)                    /* B_rr, factorised */
            for (int a = 0; a < n_r; a++)
                b_rr[(size_t)b * n_r + a] = b_cols[(size_t)r_idx[b] * n + r_idx[a]];
        int info = 0, nr = n_r;
        if (n_r) {
            lapack_dgetrf(&nr, &nr, b_rr, &nr, b_piv, &info);
            if (info != 0)
                break;                                   /* singular: numpy's LinAlgError ends the prediction */
        }
        SubSolve w = {lin, s_idx, r_idx, n_s, n_r, b_cols, b_rr, b_piv, padded, tmp};
        solve_sub(&w, rhs, 1, x);
        if (k) {       /* Woodbury: the disc rows and columns replaced, A' = A_ss + left right */
            const int k2 = 2 * k;
            memset(left, 0, sizeof(double) * (size_t)n_s * k2);
            for (int j = 0; j < k; j++) {
                left[(size_t)j * n_s + n_s - k + j] = 1.0;
                memcpy(left + (size_t)(k + j) * n_s, delta_cols + (size_t)j * n_s, sizeof(double) * (size_t)n_s);
            }
            solve_sub(&w, left, k2, a_left);
            /* right (2k, n_s): delta_rows, then the units' transpose */
            for (int e = 0; e < k2; e++) {
                for (int col = 0; col < k2; col++) {
                    double s = e == col ? 1.0 : 0.0;
                    if (e < k)
                        for (int a = 0; a < n_s; a++)
                            s += delta_rows[e * n_s + a] * a_left[(size_t)col * n_s + a];
                    else
                        s += a_left[(size_t)col * n_s + n_s - k + (e - k)];
                    small[(size_t)col * k2 + e] = s;
                }
                double s = 0.0;
                if (e < k)
                    for (int a = 0; a < n_s; a++)
                        s += delta_rows[e * n_s + a] * x[a];
                else
                    s = x[n_s - k + (e - k)];
                rx[e] = s;
            }
            if (dense_solve(small, k2, rx, small_piv) != 0)
                break;
            for (int a = 0; a < n_s; a++) {
                double s = 0.0;
                for (int e = 0; e < k2; e++)
                    s += a_left[(size_t)e * n_s + a] * rx[e];
                x[a] -= s;
            }
        }
        /* the predicted normal force of each kept node */
        int any_tension = 0;
        for (int i = 0, a = 0; i < m; i++) {
            f_normal[i] = 0.0;
            if (!keep[i])
                continue;
            const double *D = d_u + 4 * i;
            double dfx = D[0] * x[a] + D[1] * x[a + 1], dfy = D[2] * x[a] + D[3] * x[a + 1];
            for (int j = 0; j < k; j++) {
                dfx += d_z[(2 * i) * k + j] * x[n_keep + j];
                dfy += d_z[(2 * i + 1) * k + j] * x[n_keep + j];
            }
            f_normal[i] = normal[2 * i] * (f[2 * i] + dfx) + normal[2 * i + 1] * (f[2 * i + 1] + dfy);
            a += 2;
        }
        /* release the nodes in tension at the edges of the contact */
        for (int i = 0; i < m; i++) {
            const int inner = i > 0 && i < m - 1 && keep[i - 1] && keep[i + 1];
            tension[i] = (unsigned char)(keep[i] && !inner && f_normal[i] < 0.0);
            any_tension |= tension[i];
        }
        if (!any_tension)
            break;
        for (int i = 0; i < m; i++)
            released[i] |= tension[i];
    }
    for (int i = 0; i < m; i++)
        added[i] = (unsigned char)(released[i] && !release[i]);
    free(d);
    free(ints);
    free(flags);
    free(c.force);
    return 0;
}

enum { INTERFACE_DONE = 0, INTERFACE_NOT_CONVERGED = 1, INTERFACE_SINGULAR = 2, INTERFACE_ROUNDS = 3 };

/* softlayer.interface.solve_interface from the modes in touching, sticking, sign and mu (m each, changed: they end
 * as the last round's), which p's modes point to. u (2m), z (k) updated in place; c the interface at the solution;
 * *iterations, *rounds. Returns INTERFACE_*, or -1 out of memory. No more than 3 m + 8 rounds (the numpy solver
 * needs at most 3 m + 2): INTERFACE_ROUNDS beyond. */
static int solve_interface(Problem *p, unsigned char *touching, unsigned char *sticking, double *sign, double *mu,
                           double *u, double *z, Contact *c, int *iterations, int *rounds)
{
    const int m = p->m, k = p->k, n_max = 2 * m + k;
    p->touching = touching;
    p->sticking = sticking;
    p->slip_sign = sign;
    p->slip_mu = mu;
    double *lu = malloc(sizeof(double) * ((size_t)n_max * n_max + 2 * (size_t)k * n_max + 2 * (size_t)m + 1));
    int *piv = malloc(sizeof(int) * (2 * (size_t)n_max + 1) + sizeof(int) * (size_t)m);
    unsigned char *flags = malloc(8 * (size_t)m + 1);
    if (!lu || !piv || !flags) {
        free(lu); free(piv); free(flags);
        return -1;
    }
    double *z_rows = lu + (size_t)n_max * n_max, *z_cols = z_rows + (size_t)k * n_max, *nat_sign = z_cols + (size_t)k * n_max;
    int *piv1 = piv + n_max, *excused = piv1 + n_max;
    unsigned char *changed = flags, *toggled = changed + m, *speculative = toggled + m, *was_sliding = speculative + m,
                  *nat_touch = was_sliding + m, *nat_stick = nat_touch + m, *release = nat_stick + m,
                  *outside = release + m;
    for (int i = 0; i < m; i++) {
        toggled[i] = speculative[i] = 0;
        excused[i] = 0;
        was_sliding[i] = (unsigned char)(p->active0[i] && p->sliding0[i]);
    }
    int status = INTERFACE_DONE;
    *iterations = 0;
    *rounds = 0;
    for (;;) {
        if (++*rounds > 3 * m + 8) { status = INTERFACE_ROUNDS; break; }
        int round_iterations = 0, have_linear = 0, nt = 0;
        for (int i = 0; i < m; i++)
            nt += touching[i] ? 2 : 0;
        const int newton_status = newton(p, u, z, c, &round_iterations, &have_linear, lu, piv, z_rows, z_cols);
        *iterations += round_iterations;
        if (newton_status != 0) { status = newton_status; break; }
        if (!modes_changed(p, c, changed))
            break;
        int any_new = 0, any_release = 0;
        for (int i = 0; i < m; i++) {
            nat_touch[i] = c->nat_touching[i];
            nat_stick[i] = c->nat_sticking[i];
            nat_sign[i] = c->nat_sign[i];
            /* a node in tension outside the disc is released whether or not it toggled (twice per node at most) */
            outside[i] = (unsigned char)(touching[i] && !nat_touch[i] && c->penetration[i] <= 0.0
                                         && c->normal[i] < 0.0 && excused[i] < 2);
            any_new |= changed[i] && (!toggled[i] || outside[i]);
        }
        if (!any_new) {
            /* the laws jump there: keep contact as frozen and friction within its bound, one more round */
            for (int i = 0; i < m; i++) {
                if (changed[i]) {
                    nat_touch[i] = touching[i];
                    nat_stick[i] = (unsigned char)(c->within_bound[i] && touching[i]);
                }
                touching[i] = nat_touch[i];
                sticking[i] = nat_stick[i];
                sign[i] = nat_sign[i];
                mu[i] = changed[i] ? (was_sliding[i] ? p->mu_k : p->mu_s) : p->mu_k;
            }
            ++*rounds;
            round_iterations = 0;
            status = newton(p, u, z, c, &round_iterations, &have_linear, lu, piv, z_rows, z_cols);
            *iterations += round_iterations;
            break;
        }
        for (int i = 0; i < m; i++) {
            /* a node that the laws take back after the prediction released it has not toggled */
            toggled[i] |= changed[i] && !(speculative[i] && nat_touch[i]);
            excused[i] += outside[i];
            release[i] = (unsigned char)(touching[i] && !nat_touch[i]);
            any_release |= release[i];
            speculative[i] = 0;
        }
        if (any_release && have_linear) {
            const int n = nt + k;
            for (int e = 0; e < n; e++)
                piv1[e] = piv[e] + 1;
            Linear lin = {lu, piv1, nt, n, z_rows, z_cols, p->banded && nt > 0 ? p->banded : NULL};
            if (predict_release(p, u, z, &lin, release, speculative) != 0) { status = -1; break; }
            for (int i = 0; i < m; i++)
                if (speculative[i])
                    nat_touch[i] = nat_stick[i] = 0;
        }
        for (int i = 0; i < m; i++) {
            touching[i] = nat_touch[i];
            sticking[i] = nat_stick[i];
            sign[i] = nat_sign[i];
            mu[i] = p->mu_k;
        }
    }
    free(lu);
    free(piv);
    free(flags);
    return status;
}

static void release(Py_buffer *views, int count)
{
    for (int i = 0; i < count; i++)
        PyBuffer_Release(&views[i]);
}

/* The ``count`` buffers of the tuple ``arrays``, C-contiguous and writable from ``first_output`` on, each checked
 * against its (bytes, item size) in ``spec``; else ValueError naming ``call`` and the argument, nothing held. The
 * Python wrappers build the arrays; the checks keep a wrong call from reading or writing out of bounds. */
static int acquire(const char *call, PyObject *arrays, Py_buffer *views, int count, int first_output,
                   const Py_ssize_t (*spec)[2])
{
    if (PyTuple_GET_SIZE(arrays) != count) {
        PyErr_Format(PyExc_ValueError, "%s: expected %d arrays, got %zd", call, count, PyTuple_GET_SIZE(arrays));
        return -1;
    }
    for (int i = 0; i < count; i++) {
        const int flags = PyBUF_C_CONTIGUOUS | (i >= first_output ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(arrays, i), &views[i], flags) != 0) {
            release(views, i);
            return -1;
        }
        if (views[i].len != spec[i][0] || views[i].itemsize != spec[i][1]) {
            PyErr_Format(PyExc_ValueError, "%s: array argument %d holds %zd bytes of %zd, needs %zd of %zd", call, i,
                         views[i].len, views[i].itemsize, spec[i][0], spec[i][1]);
            release(views, i + 1);
            return -1;
        }
    }
    return 0;
}

/* Python entry: newton(ints, reals, arrays) -> (status, iterations, have_linear). See softlayer.interface. */
enum {  /* the array arguments, in order */
    A_X0, A_UFREE, A_XPREV, A_VOFFSET, A_AREA, A_ELONG0, A_POSEPREV, A_ACTIVE0, A_SLIDING0,
    A_POSE0, A_TWIST0, A_P, A_T, A_A, A_B_VEC, A_B_MAT, A_G, A_TOUCHING, A_STICKING, A_SIGN, A_MU,
    A_U, A_Z,
    A_FORCE, A_NORMAL, A_TANGENTIAL, A_PENETRATION, A_RATE, A_SLIP_VELOCITY, A_ACTIVE, A_SLIDING, A_ELONGATION,
    A_WRENCH, A_ENERGY,
    A_NAT_TOUCHING, A_NAT_STICKING, A_NAT_SIGN, A_WITHIN, A_CHANGED, A_DFDX, A_DFDV, A_DTHETA, A_DOMEGA, A_ARM,
    A_LU, A_PIV, A_ZROWS, A_ZCOLS, A_COUNT
};

/* The (bytes, item size) of newton's array arguments (the first A_LU of them: interface's), for m nodes, k disc
 * unknowns and an n x n Newton matrix. */
static void newton_spec(Py_ssize_t m, Py_ssize_t k, Py_ssize_t n, Py_ssize_t (*spec)[2])
{
    const Py_ssize_t d = sizeof(double), i4 = sizeof(int);
    const Py_ssize_t all[A_COUNT][2] = {
        {2 * m * d, d}, {2 * m * d, d}, {2 * m * d, d}, {2 * m * d, d}, {m * d, d}, {m * d, d}, {3 * d, d}, {m, 1},
        {m, 1}, {3 * d, d}, {3 * d, d}, {3 * k * d, d}, {3 * k * d, d}, {k * k * d, d}, {k * d, d},
        {3 * k * d, d}, {4 * m * m * d, d}, {m, 1}, {m, 1}, {m * d, d}, {m * d, d},
        {2 * m * d, d}, {k * d, d},
        {2 * m * d, d}, {m * d, d}, {m * d, d}, {m * d, d}, {m * d, d}, {m * d, d}, {m, 1}, {m, 1}, {m * d, d},
        {3 * d, d}, {d, d}, {m, 1}, {m, 1}, {m * d, d}, {m, 1}, {m, 1}, {4 * m * d, d}, {4 * m * d, d},
        {2 * m * d, d}, {2 * m * d, d}, {2 * m * d, d}, {n * n * d, d}, {n * i4, i4}, {k * n * d, d}, {n * k * d, d}};
    memcpy(spec, all, sizeof all);
}

/* The interface outputs among newton's (and interface's) array arguments. */
static Contact newton_contact(Py_buffer *v)
{
#define BUF(i) (v[i].buf)
    return (Contact){BUF(A_FORCE), BUF(A_NORMAL), BUF(A_TANGENTIAL), BUF(A_PENETRATION), BUF(A_RATE),
                     BUF(A_SLIP_VELOCITY), BUF(A_ELONGATION), BUF(A_WRENCH), BUF(A_ENERGY), BUF(A_NAT_SIGN),
                     BUF(A_ACTIVE), BUF(A_SLIDING), BUF(A_NAT_TOUCHING), BUF(A_NAT_STICKING), BUF(A_WITHIN),
                     BUF(A_DFDX), BUF(A_DFDV), BUF(A_DTHETA), BUF(A_DOMEGA), BUF(A_ARM)};
#undef BUF
}

/* The numbers of newton's and interface's arguments (m, k, max_iter and the law's nine reals) into p, the rest of p
 * cleared, and their array tuple: 0, or -1 with the error set. */
static int parse_newton_args(PyObject *args, Problem *p, PyObject **arrays)
{
    memset(p, 0, sizeof *p);
    return PyArg_ParseTuple(args, "iiiddddddddd" "O!", &p->m, &p->k, &p->max_iter, &p->k_n, &p->r_n, &p->k_t,
                            &p->r_t, &p->mu_s, &p->mu_k, &p->radius, &p->gain, &p->tol, &PyTuple_Type, arrays) ? 0 : -1;
}

/* The step's data among newton's (and interface's) array arguments into p, and the frozen modes where ``modes``. */
static void newton_problem(Problem *p, Py_buffer *v, int modes)
{
#define BUF(i) (v[i].buf)
    p->X0 = BUF(A_X0); p->u_free = BUF(A_UFREE); p->X_prev = BUF(A_XPREV); p->v_offset = BUF(A_VOFFSET);
    p->area = BUF(A_AREA); p->elongation0 = BUF(A_ELONG0); p->pose_prev = BUF(A_POSEPREV);
    p->active0 = BUF(A_ACTIVE0); p->sliding0 = BUF(A_SLIDING0); p->pose0 = BUF(A_POSE0); p->twist0 = BUF(A_TWIST0);
    p->P = BUF(A_P); p->T = BUF(A_T); p->A = BUF(A_A); p->b = BUF(A_B_VEC); p->B = BUF(A_B_MAT); p->G = BUF(A_G);
    if (modes) {
        p->touching = BUF(A_TOUCHING); p->sticking = BUF(A_STICKING); p->slip_sign = BUF(A_SIGN);
        p->slip_mu = BUF(A_MU);
    }
#undef BUF
}

static PyObject *py_newton(PyObject *self, PyObject *args)
{
    Problem p;
    PyObject *arrays;
    (void)self;
    if (parse_newton_args(args, &p, &arrays) != 0)
        return NULL;
    const int m = p.m, k = p.k;
    /* the Newton matrix's size n = 2 (touching nodes) + k sizes its outputs */
    Py_ssize_t n = k;
    Py_buffer touching;
    if (!PyTuple_Check(arrays) || PyTuple_GET_SIZE(arrays) <= A_TOUCHING
        || PyObject_GetBuffer(PyTuple_GET_ITEM(arrays, A_TOUCHING), &touching, PyBUF_C_CONTIGUOUS) != 0) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "newton: the modes' touching array is missing");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < m && i < touching.len; i++)
        n += ((const unsigned char *)touching.buf)[i] ? 2 : 0;
    PyBuffer_Release(&touching);
    Py_ssize_t spec[A_COUNT][2];
    newton_spec(m, k, n, spec);
    Py_buffer v[A_COUNT];
    if (acquire("newton", arrays, v, A_COUNT, A_U, spec) != 0)
        return NULL;
#define BUF(i) (v[i].buf)
    newton_problem(&p, v, 1);
    Contact c = newton_contact(v);
    int iterations = 0, have_linear = 0;
    int status = newton(&p, BUF(A_U), BUF(A_Z), &c, &iterations, &have_linear, BUF(A_LU), BUF(A_PIV),
                        BUF(A_ZROWS), BUF(A_ZCOLS));
    /* the nodes whose modes by the laws differ from the frozen ones (softlayer.interface._changed) */
    if (status == 0)
        modes_changed(&p, &c, BUF(A_CHANGED));
    else
        memset(BUF(A_CHANGED), 0, (size_t)m);
#undef BUF
    release(v, A_COUNT);
    if (status < 0)
        return PyErr_NoMemory();
    return Py_BuildValue("iii", status, iterations, have_linear);
}

/* Python entry: interface(ints, reals, arrays) -> (status, iterations, rounds): solve_interface from the frozen
 * modes given, with newton's arguments less its last four (the Newton matrix); ``changed`` ends as the last
 * round's. Status: 0 converged, 1 not converged, 2 singular Newton matrix, 3 too many rounds. */
static PyObject *py_interface(PyObject *self, PyObject *args)
{
    Problem p;
    PyObject *arrays;
    (void)self;
    if (parse_newton_args(args, &p, &arrays) != 0)
        return NULL;
    const int m = p.m, k = p.k;
    if (m < 0 || k < 0) {
        PyErr_SetString(PyExc_ValueError, "interface: m and k must be >= 0");
        return NULL;
    }
    Py_ssize_t spec[A_LU][2];
    newton_spec(m, k, 0, spec);
    Py_buffer v[A_LU];
    if (acquire("interface", arrays, v, A_LU, A_U, spec) != 0)
        return NULL;
    unsigned char *flags = malloc(2 * (size_t)m + 1);
    double *modes = malloc(sizeof(double) * (2 * (size_t)m + 1));
    if (!flags || !modes) {
        free(flags); free(modes);
        release(v, A_LU);
        return PyErr_NoMemory();
    }
#define BUF(i) (v[i].buf)
    memcpy(flags, BUF(A_TOUCHING), (size_t)m);
    memcpy(flags + m, BUF(A_STICKING), (size_t)m);
    memcpy(modes, BUF(A_SIGN), sizeof(double) * (size_t)m);
    memcpy(modes + m, BUF(A_MU), sizeof(double) * (size_t)m);
    newton_problem(&p, v, 0);              /* the modes are solve_interface's own, from the copies above */
    Contact c = newton_contact(v);
    int iterations = 0, rounds = 0;
    int status = solve_interface(&p, flags, flags + m, modes, modes + m, BUF(A_U), BUF(A_Z), &c, &iterations,
                                 &rounds);
    if (status >= 0)
        modes_changed(&p, &c, BUF(A_CHANGED));
#undef BUF
    free(flags);
    free(modes);
    release(v, A_LU);
    if (status < 0)
        return PyErr_NoMemory();
    return Py_BuildValue("iii", status, iterations, rounds);
}

/* Python entry: evaluate(...) -> None, the interface at (u, z) under the given modes (evaluate_contact with
 * derivatives, the disc's among them). The array arguments, in order: */
enum {
    E_X0, E_XPREV, E_VOFFSET, E_AREA, E_ELONG0, E_POSEPREV, E_ACTIVE0, E_SLIDING0, E_POSE0, E_TWIST0, E_P, E_T,
    E_TOUCHING, E_STICKING, E_SIGN, E_MU, E_U, E_Z,
    E_FORCE, E_NORMAL, E_TANGENTIAL, E_PENETRATION, E_RATE, E_SLIP_VELOCITY, E_ACTIVE, E_SLIDING, E_ELONGATION,
    E_WRENCH, E_ENERGY, E_NAT_TOUCHING, E_NAT_STICKING, E_NAT_SIGN, E_WITHIN, E_DFDX, E_DFDV, E_DTHETA, E_DOMEGA,
    E_ARM, E_COUNT
};

static PyObject *py_evaluate(PyObject *self, PyObject *args)
{
    Problem p;
    PyObject *arrays;
    (void)self;
    memset(&p, 0, sizeof p);
    if (!PyArg_ParseTuple(args, "iiddddddddO!", &p.m, &p.k, &p.k_n, &p.r_n, &p.k_t, &p.r_t, &p.mu_s, &p.mu_k,
                          &p.radius, &p.gain, &PyTuple_Type, &arrays))
        return NULL;
    const Py_ssize_t m = p.m, k = p.k, d = 8;
    const Py_ssize_t spec[E_COUNT][2] = {
        {2 * m * d, d}, {2 * m * d, d}, {2 * m * d, d}, {m * d, d}, {m * d, d}, {3 * d, d}, {m, 1}, {m, 1},
        {3 * d, d}, {3 * d, d}, {3 * k * d, d}, {3 * k * d, d}, {m, 1}, {m, 1}, {m * d, d}, {m * d, d},
        {2 * m * d, d}, {k * d, d},
        {2 * m * d, d}, {m * d, d}, {m * d, d}, {m * d, d}, {m * d, d}, {m * d, d}, {m, 1}, {m, 1}, {m * d, d},
        {3 * d, d}, {d, d}, {m, 1}, {m, 1}, {m * d, d}, {m, 1}, {4 * m * d, d}, {4 * m * d, d}, {2 * m * d, d},
        {2 * m * d, d}, {2 * m * d, d}};
    Py_buffer v[E_COUNT];
    if (acquire("evaluate", arrays, v, E_COUNT, E_FORCE, spec) != 0)
        return NULL;
#define BUF(i) (v[i].buf)
    p.X0 = BUF(E_X0); p.X_prev = BUF(E_XPREV); p.v_offset = BUF(E_VOFFSET); p.area = BUF(E_AREA);
    p.elongation0 = BUF(E_ELONG0); p.pose_prev = BUF(E_POSEPREV); p.active0 = BUF(E_ACTIVE0);
    p.sliding0 = BUF(E_SLIDING0); p.pose0 = BUF(E_POSE0); p.twist0 = BUF(E_TWIST0); p.P = BUF(E_P); p.T = BUF(E_T);
    p.touching = BUF(E_TOUCHING); p.sticking = BUF(E_STICKING); p.slip_sign = BUF(E_SIGN); p.slip_mu = BUF(E_MU);
    Contact c = {BUF(E_FORCE), BUF(E_NORMAL), BUF(E_TANGENTIAL), BUF(E_PENETRATION), BUF(E_RATE),
                 BUF(E_SLIP_VELOCITY), BUF(E_ELONGATION), BUF(E_WRENCH), BUF(E_ENERGY), BUF(E_NAT_SIGN),
                 BUF(E_ACTIVE), BUF(E_SLIDING), BUF(E_NAT_TOUCHING), BUF(E_NAT_STICKING), BUF(E_WITHIN),
                 BUF(E_DFDX), BUF(E_DFDV), BUF(E_DTHETA), BUF(E_DOMEGA), BUF(E_ARM)};
    evaluate(&p, BUF(E_U), BUF(E_Z), 1, &c);
#undef BUF
    release(v, E_COUNT);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------------------------------------------------
 * One BDF2 step of the layer (softlayer.dynamics.LayerIntegrator.advance): the free response, the candidate nodes,
 * the interface's active-set solve (solve_interface), the contact response and the dissipation rates. Anything
 * else (a candidate not yet in the compliance pool, an interface that does not converge, a node outside the
 * candidates inside the disc) returns a status and changes nothing: the caller then takes the step in Python,
 * which handles every case.
 */
enum { ADVANCE_DONE = 0, ADVANCE_ADMIT = 1, ADVANCE_NEWTON = 2, ADVANCE_INSIDE = 4 };   /* 3: no longer */

typedef struct {
    int n, t, kd, k, max_iter, pool;                 /* free DOFs, top nodes, half-bandwidth, disc unknowns, slots */
    int have_free;                                   /* u_new holds the free response already (a call after ADMIT) */
    int windowed;                                    /* solve the Newton steps on a window's banded system */
    const double *band, *reverse;                    /* A's upper band and its factor in reverse DOF order */
    double gain, a, b, ratio, h, radius, near, tol, k_n, r_n, k_t, r_t, mu_s, mu_k;
    const int *indptr, *indices;                     /* the CSR pattern of the mass and damping matrices */
    const double *M_data, *C_data, *factor, *u, *u_prev, *v, *v_prev;
    const double *C_band, *K_band;                   /* the damping's and stiffness's upper bands, as factor */
    const long long *top_dofs, *slot;
    const double *X0, *area, *elongation0, *pose0, *twist0, *P, *T, *A, *b_law, *B, *z0, *pose_prev, *block;
    const unsigned char *active0, *sliding0;
    /* outputs: n_free vectors, then per candidate (the first m entries of arrays sized for all top nodes) */
    double *u_new, *v_new, *response, *u_top;
    long long *cand;
    double *u_c, *z;
    Contact out;
    double *scalars;     /* power of the material and contact dampers [W], v_mid^T C v_mid [W], friction sum [J],
                          * strain energy u^T K u / 2 [J]; nodes with a normal force, their span [m], the surface's
                          * largest downward displacement [m] */
} Advance;

/* ya = A xa and yb = B xb for two matrices on one CSR pattern, in one pass; each row's sum in two halves (the
 * even and the odd entries), so that the additions do not wait on one another */
static void csr_matvec2(int n, const int *indptr, const int *indices, const double *A, const double *xa,
                        const double *B, const double *xb, double *ya, double *yb)
{
    for (int i = 0; i < n; i++) {
        double sa0 = 0.0, sa1 = 0.0, sb0 = 0.0, sb1 = 0.0;
        int j = indptr[i];
        const int end = indptr[i + 1];
        for (; j + 1 < end; j += 2) {
            const int c0 = indices[j], c1 = indices[j + 1];
            sa0 += A[j] * xa[c0];
            sa1 += A[j + 1] * xa[c1];
            sb0 += B[j] * xb[c0];
            sb1 += B[j + 1] * xb[c1];
        }
        if (j < end) {
            sa0 += A[j] * xa[indices[j]];
            sb0 += B[j] * xb[indices[j]];
        }
        ya[i] = sa0 + sa1;
        yb[i] = sb0 + sb1;
    }
}

/* out = (xa^T A xa, xb^T B xb, xc^T C xc) for three symmetric matrices given by their upper bands, each in the
 * layout of factor_columns ((n, kd + 1) C-contiguous: A[j - d, j] at A[j (kd + 1) + kd - d]), in one pass: each
 * off-diagonal entry is read once and counted twice. Half the multiplications of products over the full CSR
 * pattern, and no index loads. */
static void band_quadratic3(int n, int kd, const double *A, const double *xa, const double *B, const double *xb,
                            const double *C, const double *xc, double out[3])
{
    const int ld = kd + 1;
    double diag_a = 0.0, diag_b = 0.0, diag_c = 0.0, off_a = 0.0, off_b = 0.0, off_c = 0.0;
    for (int j = 0; j < n; j++) {
        const double *a = A + (size_t)j * ld + kd, *b = B + (size_t)j * ld + kd, *c = C + (size_t)j * ld + kd;
        const int reach = j < kd ? j : kd;
        double sa = 0.0, sb = 0.0, sc = 0.0;
        for (int d = 1; d <= reach; d++) {
            sa += a[-d] * xa[j - d];
            sb += b[-d] * xb[j - d];
            sc += c[-d] * xc[j - d];
        }
        diag_a += a[0] * xa[j] * xa[j];
        diag_b += b[0] * xb[j] * xb[j];
        diag_c += c[0] * xc[j] * xc[j];
        off_a += sa * xa[j];
        off_b += sb * xb[j];
        off_c += sc * xc[j];
    }
    out[0] = diag_a + 2.0 * off_a;
    out[1] = diag_b + 2.0 * off_b;
    out[2] = diag_c + 2.0 * off_c;
}

/* x = A^-1 x for A = U^T U, U upper with kd superdiagonals in LAPACK's band storage (column j of the band at
 * f[j (kd + 1)], U[i, j] at f[j (kd + 1) + kd + i - j]): what LAPACK's dpbtrs does, row by row in both passes.
 * Each row's sum is split in two, with the term of the row just solved added last: the chain of dependent
 * operations from one row to the next is then one multiply-add and one multiply (the reciprocal of each diagonal
 * entry does not depend on x, so its division stays off that chain). Two savings for the compliance columns (unit
 * vectors): the forward pass starts at row ``start`` (the rows before it must be zero: they stay zero), and the
 * backward one stops at row lo (the rows below it are set to NaN: not solved). */
static void banded_substitute(int n, int kd, const double *f, double *x, int start, int lo)
{
    const int ld = kd + 1;
    for (int j = start; j < n; j++) {                /* U^T y = x, forward: U[i, j] for i < j in column j */
        const double *col = f + (size_t)j * ld + kd - j;       /* col[i] = U[i, j] */
        const int first = j - kd > start ? j - kd : start;
        double s0 = x[j], s1 = 0.0;
        int i = first;
        for (; i + 2 < j; i += 2) {
            s0 -= col[i] * x[i];
            s1 -= col[i + 1] * x[i + 1];
        }
        for (; i < j - 1; i++)
            s0 -= col[i] * x[i];
        double s = s0 + s1;
        if (j > first)
            s -= col[j - 1] * x[j - 1];
        x[j] = s * (1.0 / col[j]);
    }
    for (int i = n - 1; i >= lo; i--) {              /* U x = y, backward: U[i, j] for j > i in row i */
        const double *row = f + (size_t)i * ld + kd;           /* row[j kd] = U[i, i + j] */
        const int last = i + kd < n - 1 ? kd : n - 1 - i;
        double s0 = x[i], s1 = 0.0;
        int j = last;
        for (; j > 2; j -= 2) {
            s0 -= row[(size_t)j * kd] * x[i + j];
            s1 -= row[(size_t)(j - 1) * kd] * x[i + j - 1];
        }
        for (; j > 1; j--)
            s0 -= row[(size_t)j * kd] * x[i + j];
        double s = s0 + s1;
        if (last >= 1)
            s -= row[kd] * x[i + 1];
        x[i] = s * (1.0 / row[0]);
    }
    for (int e = 0; e < lo; e++)
        x[e] = NAN;
}

static void banded_solve(const Advance *g, double *x)
{
    banded_substitute(g->n, g->kd, g->factor, x, 0, 0);
}

/* X = A^-1 X in place for r right-hand sides (X (n, r), row-major), each column by banded_substitute (from its
 * first row that is not zero, down to row lo); column: n numbers of work space where r > 1. */
static void banded_solve_many(int n, int kd, const double *f, double *x, int r, int lo, double *column)
{
    for (int c = 0; c < r; c++) {
        int start = 0;
        while (start < n && x[(size_t)start * r + c] == 0.0)
            start++;
        if (r == 1) {
            banded_substitute(n, kd, f, x, start, lo);
            continue;
        }
        for (int i = 0; i < n; i++)
            column[i] = x[(size_t)i * r + c];
        banded_substitute(n, kd, f, column, start, lo);
        for (int i = 0; i < n; i++)
            x[(size_t)i * r + c] = column[i];
    }
}

/* Python entry: solve(factor, x, lo): x = A^-1 x in place, factor the (n, kd + 1) C-contiguous band of
 * softlayer.model.CondensedOperator.factor_columns, x (n, r) C-contiguous float64; rows below lo not solved. */
static PyObject *py_solve(PyObject *self, PyObject *args)
{
    PyObject *factor_obj, *x_obj;
    int lo;
    Py_buffer fv, xv;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOi", &factor_obj, &x_obj, &lo))
        return NULL;
    if (PyObject_GetBuffer(factor_obj, &fv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) != 0)
        return NULL;
    if (PyObject_GetBuffer(x_obj, &xv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND | PyBUF_WRITABLE) != 0) {
        PyBuffer_Release(&fv);
        return NULL;
    }
    const char *bad = NULL;
    if (fv.ndim != 2 || fv.itemsize != 8 || strcmp(fv.format, "d") != 0 || fv.shape[1] < 1)
        bad = "the factor must be a (n, kd + 1) float64 array";
    else if (xv.itemsize != 8 || strcmp(xv.format, "d") != 0 || xv.ndim < 1 || xv.ndim > 2 || xv.shape[0] != fv.shape[0])
        bad = "x must be a float64 array (n,) or (n, r) with the factor's n rows";
    else if (lo < 0 || lo > fv.shape[0])
        bad = "lo must be within 0..n";
    else if (fv.shape[0] > INT_MAX || (xv.ndim == 2 && xv.shape[1] > INT_MAX))
        bad = "the arrays are too large";
    if (bad) {
        PyErr_Format(PyExc_ValueError, "solve: %s", bad);
    } else {
        const int n = (int)fv.shape[0], kd = (int)fv.shape[1] - 1, r = xv.ndim == 2 ? (int)xv.shape[1] : 1;
        double *column = r > 1 ? malloc(sizeof(double) * (size_t)(n > 0 ? n : 1)) : NULL;
        if (r > 1 && !column) {
            PyBuffer_Release(&fv);
            PyBuffer_Release(&xv);
            return PyErr_NoMemory();
        }
        Py_BEGIN_ALLOW_THREADS
        banded_solve_many(n, kd, fv.buf, xv.buf, r, lo, column);
        Py_END_ALLOW_THREADS
        free(column);
    }
    PyBuffer_Release(&fv);
    PyBuffer_Release(&xv);
    if (bad)
        return NULL;
    Py_RETURN_NONE;
}

static void disc_pose(const double *pose0, const double *P, const double *z, int k, double *pose)
{
    for (int a = 0; a < 3; a++) {
        pose[a] = pose0[a];
        if (k) {
            double s = 0.0;
            for (int j = 0; j < k; j++)
                s += P[a * k + j] * z[j];
            pose[a] += s;
        }
    }
}

/* The kd x kd (or smaller, at the end) leading block of U[s:, s:]^T U[s:, s:] for the upper band factor f
 * (column layout of factor_columns): B^T B with B = U[s:s + kd, s:s + kd], into T (size x size), row-major. */
static int trailing_corner(const double *f, int n, int kd, int s, double *T)
{
    const int ld = kd + 1, size = kd < n - s ? kd : n - s;
    for (int a = 0; a < size; a++)
        for (int b = a; b < size; b++) {
            double sum = 0.0;
            for (int i = 0; i <= a; i++)                   /* U[s + i, s + a] U[s + i, s + b] */
                sum += f[(size_t)(s + a) * ld + kd + i - a] * f[(size_t)(s + b) * ld + kd + i - b];
            T[a * size + b] = T[b * size + a] = sum;
        }
    return size;
}

/* S, the Schur complement of the step operator A onto the window [start, stop) of the free DOFs, as its upper
 * band in the column layout of factor_columns (w, kd + 1): A's band within the window, its leading corner from the
 * factor (softlayer.model.CondensedOperator._window_columns), its trailing one from the reverse factor. */
static void window_schur(const Advance *g, int start, int stop, double *S)
{
    const int kd = g->kd, ld = kd + 1, w = stop - start, n = g->n;
    double T[64 * 64];
    for (int c = 0; c < w; c++)
        for (int r = 0; r <= kd; r++)                      /* entry r of column c: row c - (kd - r) */
            S[(size_t)c * ld + r] = c - (kd - r) >= 0 ? g->band[(size_t)(start + c) * ld + r] : 0.0;
    if (start > 0) {
        const int size = trailing_corner(g->factor, n, kd, start, T);
        for (int a = 0; a < size; a++)
            for (int b = a; b < size; b++)
                S[(size_t)b * ld + kd + a - b] = T[a * size + b];
    }
    if (stop < n) {                                        /* reversed index a' is window DOF w - 1 - a' */
        const int size = trailing_corner(g->reverse, n, kd, n - stop, T);
        for (int a = 0; a < size; a++)
            for (int b = a; b < size; b++) {
                const int i = w - 1 - a, j = w - 1 - b;    /* i >= j: column i, row j */
                S[(size_t)i * ld + kd + j - i] = T[a * size + b];
            }
    }
}

/* The window [start, stop) of the free DOFs for the banded Newton of the m candidates: their DOFs, widened by kd
 * each side and to at least 2 kd + 2 (room for both of S's corners). Returns 0 where the layer is too short. */
static int window_of(const Advance *g, int m, int *start, int *stop)
{
    const int kd = g->kd, n = g->n;
    int lo = n, hi = -1;
    for (int p = 0; p < m; p++)
        for (int a = 0; a < 2; a++) {
            const int dof = (int)g->top_dofs[2 * g->cand[p] + a];
            lo = dof < lo ? dof : lo;
            hi = dof > hi ? dof : hi;
        }
    int s0 = lo - kd > 0 ? lo - kd : 0, s1 = hi + kd + 1 < n ? hi + kd + 1 : n;
    while (s1 - s0 < 2 * kd + 2 && (s0 > 0 || s1 < n)) {
        if (s1 < n) s1++;
        if (s0 > 0 && s1 - s0 < 2 * kd + 2) s0--;
    }
    *start = s0;
    *stop = s1;
    return s1 - s0 >= 2 * kd + 2;
}

/* Returns ADVANCE_*, or -1 out of memory; *m_out candidates, *iterations Newton iterations in *rounds rounds. */
static int advance(Advance *g, int *m_out, int *iterations, int *rounds)
{
    *rounds = 1;
    const int n = g->n, t = g->t, k = g->k;
    double *work = malloc(sizeof(double) * (size_t)(3 * n + 2 * t));
    if (!work)
        return -1;
    /* the free response is kept in u_new until the step's end is known (so that a second call after ADMIT, with
     * have_free, reuses it) */
    double *bv = work, *ba = work + n, *y = work + 2 * n, *X_free = work + 3 * n;
    double *u_free = g->u_new;
    int status = ADVANCE_DONE;
    for (int i = 0; i < n; i++) {
        bv[i] = g->b * g->u_prev[i] - g->a * g->u[i];
        ba[i] = g->b * g->v_prev[i] - g->a * g->v[i];
        y[i] = g->gain * bv[i] + ba[i];
    }
    if (!g->have_free) {
        /* rhs = -(M (gain bv + ba)) - C bv, then the free response u_free = A^-1 rhs */
        csr_matvec2(n, g->indptr, g->indices, g->M_data, y, g->C_data, bv, u_free, g->response);
        for (int i = 0; i < n; i++)
            u_free[i] = -u_free[i] - g->response[i];
        banded_solve(g, u_free);
    }
    /* the candidates: in contact at the step start, or near the disc at its guessed pose */
    double pose[3];
    disc_pose(g->pose0, g->P, g->z0, k, pose);
    int m = 0, missing = 0;
    for (int i = 0; i < t; i++) {
        X_free[2 * i] = g->X0[2 * i] + u_free[g->top_dofs[2 * i]];
        X_free[2 * i + 1] = g->X0[2 * i + 1] + u_free[g->top_dofs[2 * i + 1]];
        const double dx = X_free[2 * i] - pose[0], dy = X_free[2 * i + 1] - pose[1];
        if (g->active0[i] || dx * dx + dy * dy < g->near * g->near) {
            missing |= g->slot[i] < 0;
            g->cand[m++] = i;
        }
    }
    *m_out = m;
    /* on a long layer, the Newton steps on the banded system of the window of DOFs the candidates span, and the
     * compliance between the candidates through that window (no pool) */
    int win_start = 0, win_stop = 0;
    const int windowed = g->windowed && m > 0 && k <= 8 && g->kd <= 64 && window_of(g, m, &win_start, &win_stop);
    if (missing && !windowed) { status = ADVANCE_ADMIT; goto done; }   /* the caller pools them, calls again */
    /* the step restricted to the candidates, and their compliance from the pool */
    const size_t m2 = 2 * (size_t)m, g_size = windowed ? 0 : m2 * m2;
    double *c = malloc(sizeof(double) * (10 * (size_t)m + g_size + 8 * (size_t)m + 8 * (size_t)m + 1));
    unsigned char *flags = malloc(4 * (size_t)m + 1);
    long long *slot_dof = malloc(sizeof(long long) * ((size_t)m + 1));
    if (!c || !flags || !slot_dof) { free(c); free(flags); free(slot_dof); free(work); return -1; }
    double *X0c = c, *ufc = c + m2, *Xpc = c + 2 * m2, *voc = c + 3 * m2, *areac = c + 4 * m2,
           *el0c = areac + m, *sign = el0c + m, *mu = sign + m, *G = mu + m, *deriv = G + g_size;
    unsigned char *act0c = flags, *sl0c = flags + m, *touching = flags + 2 * m, *sticking = flags + 3 * m;
    double zpose[3];
    for (int j = 0; j < k; j++)
        g->z[j] = g->z0[j];
    disc_pose(g->pose0, g->P, g->z, k, zpose);
    for (int p = 0; p < m; p++) {
        const long long i = g->cand[p];
        for (int a = 0; a < 2; a++) {
            const long long dof = g->top_dofs[2 * i + a];
            X0c[2 * p + a] = g->X0[2 * i + a];
            ufc[2 * p + a] = u_free[dof];
            Xpc[2 * p + a] = g->X0[2 * i + a] + g->u[dof];
            voc[2 * p + a] = bv[dof];
            g->u_c[2 * p + a] = (1 + g->ratio) * g->u[dof] - g->ratio * g->u_prev[dof];   /* the guess */
        }
        areac[p] = g->area[i];
        el0c[p] = g->elongation0[i];
        act0c[p] = g->active0[i];
        sl0c[p] = g->sliding0[i];
        /* the modes of the step start, plus the nodes that penetrate at the guess (softlayer.interface) */
        const double ox = X0c[2 * p] + g->u_c[2 * p] - zpose[0], oy = X0c[2 * p + 1] + g->u_c[2 * p + 1] - zpose[1];
        const int was_sliding = act0c[p] && sl0c[p];
        touching[p] = (unsigned char)(act0c[p] || ox * ox + oy * oy < g->radius * g->radius);
        sticking[p] = (unsigned char)(touching[p] && !was_sliding);
        sign[p] = was_sliding ? sign_of(el0c[p]) : 0.0;
        mu[p] = g->mu_k;
        slot_dof[p] = 2 * g->slot[i];
    }
    for (int p = 0; p < m && !windowed; p++)  /* G between the candidates, from the pool's block */
        for (int a = 0; a < 2; a++) {
            const double *row = g->block + (size_t)(slot_dof[p] + a) * g->pool;
            double *out_row = G + (2 * (size_t)p + a) * m2;
            for (int q = 0; q < m; q++) {
                out_row[2 * q] = row[slot_dof[q]];
                out_row[2 * q + 1] = row[slot_dof[q] + 1];
            }
        }
    Problem prob = {m, k, g->max_iter, g->k_n, g->r_n, g->k_t, g->r_t, g->mu_s, g->mu_k, g->radius, g->gain,
                    g->tol, X0c, ufc, Xpc, voc, areac, el0c, g->pose_prev, act0c, sl0c, g->pose0, g->twist0, g->P,
                    g->T, g->A, g->b_law, g->B, windowed ? NULL : G, touching, sticking, sign, mu, NULL};
    Contact out = g->out;
    out.dfdX = deriv;
    out.dfdV = deriv + 4 * m;
    out.d_theta = deriv + 8 * m;
    out.d_omega = deriv + 10 * m;
    out.arm = deriv + 12 * m;
    Banded banded;
    double *band_work = NULL;
    int *band_ints = NULL;
    if (windowed) {
        const int kd = g->kd, w = win_stop - win_start;
        band_work = malloc(sizeof(double) * (2 * (size_t)w * (kd + 1) + (size_t)w * (3 * kd + 1) + 2 * (size_t)w
                                             + 2 * m2 + m2 * k + (size_t)k * k + k * m2 + 8));
        band_ints = malloc(sizeof(int) * ((size_t)w + 2 * m2 + (size_t)k + 8));
        if (!band_work || !band_ints) {
            free(band_work); free(band_ints); free(slot_dof); free(c); free(flags); free(work);
            return -1;
        }
        double *S = band_work, *chol = S + (size_t)w * (kd + 1), *ab = chol + (size_t)w * (kd + 1),
               *v = ab + (size_t)w * (3 * kd + 1), *gv = v + w, *d_t = gv + w, *x2 = d_t + 2 * m2,
               *sz = x2 + m2 * k, *jzt = sz + (size_t)k * k;
        int *ipiv = band_ints, *local = ipiv + w, *loc_t = local + m2, *sz_piv = loc_t + m2;
        window_schur(g, win_start, win_stop, S);
        memcpy(chol, S, sizeof(double) * (size_t)w * (kd + 1));
        int ww = w, kdd = kd, ld = kd + 1, info = 0;
        char upper = 'U';
        lapack_dpbtrf(&upper, &ww, &kdd, chol, &ld, &info);
        if (info != 0) {                     /* S is positive definite: not expected; the numpy path then */
            free(band_work); free(band_ints); free(slot_dof); free(c); free(flags); free(work);
            return ADVANCE_NEWTON;
        }
        for (int p = 0; p < m; p++)
            for (int a = 0; a < 2; a++)
                local[2 * p + a] = (int)g->top_dofs[2 * g->cand[p] + a] - win_start;
        banded = (Banded){w, kd, S, local, ab, ipiv, 0, k, loc_t, d_t, x2, sz, jzt, v, sz_piv, chol, gv};
        prob.banded = &banded;
    }
    /* the active-set rounds of softlayer.interface.solve_interface */
    *iterations = 0;
    const int interface_status = solve_interface(&prob, touching, sticking, sign, mu, g->u_c, g->z, &out, iterations,
                                                 rounds);
    free(band_work);
    free(band_ints);
    free(slot_dof);
    if (interface_status != INTERFACE_DONE)
        status = interface_status < 0 ? -1 : ADVANCE_NEWTON;
    if (status != ADVANCE_DONE) {
        free(c);
        free(flags);
        free(work);
        return status;
    }
    /* the displacement by the contact forces, and no node outside the candidates inside the disc */
    for (int i = 0; i < n; i++)
        g->response[i] = 0.0;
    for (int p = 0; p < m; p++)
        for (int a = 0; a < 2; a++)
            g->response[g->top_dofs[2 * g->cand[p] + a]] = out.force[2 * p + a];
    banded_solve(g, g->response);
    disc_pose(g->pose0, g->P, g->z, k, zpose);
    for (int i = 0, p = 0; i < t; i++) {
        g->u_top[2 * i] = u_free[g->top_dofs[2 * i]] + g->response[g->top_dofs[2 * i]];
        g->u_top[2 * i + 1] = u_free[g->top_dofs[2 * i + 1]] + g->response[g->top_dofs[2 * i + 1]];
        if (p < m && g->cand[p] == i) { p++; continue; }
        const double dx = g->X0[2 * i] + g->u_top[2 * i] - zpose[0];
        const double dy = g->X0[2 * i + 1] + g->u_top[2 * i + 1] - zpose[1];
        if (dx * dx + dy * dy < g->radius * g->radius) { status = ADVANCE_INSIDE; goto candidates_done; }
    }
    /* commit: u, v at the step end and the dissipation rates (LayerIntegrator._rates) */
    for (int i = 0; i < n; i++) {
        g->u_new[i] = u_free[i] + g->response[i];          /* in place: u_free is u_new */
        g->v_new[i] = g->gain * g->u_new[i] + bv[i];
        y[i] = (g->u_new[i] - g->u[i]) / g->h;                            /* v_mid */
    }
    /* v_new^T C v_new, v_mid^T C v_mid and u_new^T K u_new */
    double forms[3];
    band_quadratic3(n, g->kd, g->C_band, g->v_new, g->C_band, y, g->K_band, g->u_new, forms);
    const double material = forms[0], mid = forms[1], strain = forms[2];
    double dampers = 0.0, friction = 0.0;
    for (int p = 0; p < m; p++) {
        const double rate = out.rate[p], v_t = out.slip_velocity[p];
        const double active = out.active[p], stick = out.active[p] && !out.sliding[p];
        dampers += areac[p] * (g->r_n * active * rate * rate + g->r_t * stick * v_t * v_t);
        const double s0 = el0c[p] * (double)act0c[p];
        friction += fabs(out.tangential[p] * (g->h * v_t - (out.elongation[p] - s0)) * (double)out.sliding[p]);
    }
    g->scalars[0] = material;
    g->scalars[1] = dampers;
    g->scalars[2] = mid;
    g->scalars[3] = friction;
    g->scalars[4] = 0.5 * strain;
    /* what the layer reports (LayerIntegrator._commit): the nodes with a normal contact force, the span between
     * the outermost of them (0 with fewer than two), and the surface's largest downward displacement (>= 0) */
    double lowest_x = INFINITY, highest_x = -INFINITY, deepest = 0.0;
    int pressed = 0;
    for (int p = 0; p < m; p++)
        if (out.normal[p] > 0.0) {
            const double x = g->X0[2 * g->cand[p]] + g->u_top[2 * g->cand[p]];
            lowest_x = x < lowest_x ? x : lowest_x;
            highest_x = x > highest_x ? x : highest_x;
            pressed++;
        }
    for (int i = 0; i < t; i++)
        deepest = -g->u_top[2 * i + 1] > deepest ? -g->u_top[2 * i + 1] : deepest;
    g->scalars[5] = pressed;
    g->scalars[6] = pressed > 1 ? highest_x - lowest_x : 0.0;
    g->scalars[7] = deepest;
candidates_done:
    free(c);
    free(flags);
done:
    free(work);
    return status;
}

static PyObject *py_advance(PyObject *self, PyObject *args)
{
    Advance g;
    int nnz;
    PyObject *arrays;
    (void)self;
    if (!PyArg_ParseTuple(args, "iiiiiiiii" "dddddddddddddd" "O!", &g.n, &g.t, &g.kd, &g.k, &g.max_iter, &g.pool,
                          &nnz, &g.have_free, &g.windowed, &g.gain, &g.a, &g.b, &g.ratio, &g.h, &g.radius, &g.near, &g.tol, &g.k_n,
                          &g.r_n, &g.k_t, &g.r_t, &g.mu_s, &g.mu_k, &PyTuple_Type, &arrays))
        return NULL;
    enum { COUNT = 52, FIRST_OUTPUT = 30 };
    const Py_ssize_t n = g.n, t = g.t, k = g.k, d = 8, i4 = sizeof(int), i8 = sizeof(long long);
    /* the operator's band and its factor in reverse DOF order, for the banded Newton (empty where not windowed) */
    const Py_ssize_t window_band = g.windowed ? (g.kd + 1) * n * d : 0;
    /* (bytes, item size) of each array, inputs then outputs */
    const Py_ssize_t spec[COUNT][2] = {
        {(n + 1) * i4, i4}, {nnz * i4, i4}, {nnz * d, d}, {nnz * d, d}, {(g.kd + 1) * n * d, d},
        {(g.kd + 1) * n * d, d},
        {n * d, d}, {n * d, d}, {n * d, d}, {n * d, d},
        {2 * t * i8, i8}, {2 * t * d, d}, {t * d, d}, {t, 1}, {t, 1}, {t * d, d},
        {3 * d, d}, {3 * d, d}, {3 * k * d, d}, {3 * k * d, d}, {k * k * d, d}, {k * d, d}, {3 * k * d, d},
        {k * d, d},
        {3 * d, d}, {t * i8, i8}, {(Py_ssize_t)g.pool * g.pool * d, d}, {window_band, d}, {window_band, d},
        {(g.kd + 1) * n * d, d}, {n * d, d}, {n * d, d}, {n * d, d}, {2 * t * d, d}, {t * i8, i8},
        {2 * t * d, d}, {k * d, d}, {2 * t * d, d}, {t * d, d}, {t * d, d}, {t * d, d}, {t * d, d}, {t * d, d},
        {t, 1}, {t, 1}, {t * d, d}, {3 * d, d}, {9 * d, d}, {t, 1}, {t, 1}, {t * d, d}, {t, 1}};
    Py_buffer v[COUNT];
    if (acquire("advance", arrays, v, COUNT, FIRST_OUTPUT, spec) != 0)
        return NULL;
    /* the indices must stay within the vectors; the CSR arrays' own (O(nnz)) are checked once, where
     * softlayer.model.LayerModel.csr_arrays makes them (read-only) */
    const int *indptr = v[0].buf;
    const char *bad = indptr[0] != 0 || indptr[n] != nnz ? "CSR row pointers" : NULL;
    const long long *top = v[10].buf, *slot = v[25].buf;
    for (Py_ssize_t j = 0; j < 2 * t && !bad; j++)
        if (top[j] < 0 || top[j] >= n)
            bad = "top-node DOF indices";
    for (Py_ssize_t j = 0; j < t && !bad; j++)
        if (slot[j] >= g.pool / 2)
            bad = "pool slots";
    if (bad) {
        PyErr_Format(PyExc_ValueError, "advance: %s out of range", bad);
        release(v, COUNT);
        return NULL;
    }
#define BUF(i) (v[i].buf)
    g.indptr = BUF(0); g.indices = BUF(1); g.M_data = BUF(2); g.C_data = BUF(3); g.C_band = BUF(4);
    g.factor = BUF(5); g.u = BUF(6); g.u_prev = BUF(7); g.v = BUF(8); g.v_prev = BUF(9); g.top_dofs = BUF(10);
    g.X0 = BUF(11); g.area = BUF(12); g.active0 = BUF(13); g.sliding0 = BUF(14); g.elongation0 = BUF(15);
    g.pose0 = BUF(16); g.twist0 = BUF(17); g.P = BUF(18); g.T = BUF(19); g.A = BUF(20); g.b_law = BUF(21);
    g.B = BUF(22); g.z0 = BUF(23); g.pose_prev = BUF(24); g.slot = BUF(25); g.block = BUF(26);
    g.band = BUF(27); g.reverse = BUF(28); g.K_band = BUF(29); g.u_new = BUF(30); g.v_new = BUF(31);
    g.response = BUF(32); g.u_top = BUF(33); g.cand = BUF(34); g.u_c = BUF(35); g.z = BUF(36);
    /* the interface, in the order of newton's and evaluate's (the spring energy first among the scalars) */
    g.out = (Contact){BUF(37), BUF(38), BUF(39), BUF(40), BUF(41), BUF(42), BUF(45), BUF(46), BUF(47), BUF(50),
                      BUF(43), BUF(44), BUF(48), BUF(49), BUF(51), NULL, NULL, NULL, NULL, NULL};
    g.scalars = (double *)BUF(47) + 1;
#undef BUF
    int m = 0, iterations = 0, rounds = 0;
    int status = advance(&g, &m, &iterations, &rounds);
    release(v, COUNT);
    if (status < 0)
        return PyErr_NoMemory();
    return Py_BuildValue("iiii", status, m, iterations, rounds);
}

static void *lapack_function(PyObject *capi, const char *name)
{
    PyObject *capsule = PyDict_GetItemString(capi, name);       /* borrowed */
    if (!capsule || !PyCapsule_CheckExact(capsule)) {
        PyErr_Format(PyExc_ImportError, "scipy.linalg.cython_lapack has no %s", name);
        return NULL;
    }
    return PyCapsule_GetPointer(capsule, PyCapsule_GetName(capsule));
}

static PyMethodDef methods[] = {
    {"newton", py_newton, METH_VARARGS, "The frozen-mode Newton solve of the contact interface."},
    {"interface", py_interface, METH_VARARGS, "The contact interface's active-set solve."},
    {"evaluate", py_evaluate, METH_VARARGS, "The contact law with its derivatives."},
    {"advance", py_advance, METH_VARARGS, "One BDF2 step of the layer on its common path."},
    {"solve", py_solve, METH_VARARGS, "Banded Cholesky back-substitution, in place, for one or more vectors."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "softlayer's compiled contact kernel.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void)
{
    PyObject *lapack = PyImport_ImportModule("scipy.linalg.cython_lapack");
    if (!lapack)
        return NULL;
    PyObject *capi = PyObject_GetAttrString(lapack, "__pyx_capi__");
    Py_DECREF(lapack);
    if (!capi)
        return NULL;
    lapack_dgetrf = (dgetrf_fn)lapack_function(capi, "dgetrf");
    lapack_dgetrs = lapack_dgetrf ? (dgetrs_fn)lapack_function(capi, "dgetrs") : NULL;
    lapack_dgbtrf = lapack_dgetrs ? (dgbtrf_fn)lapack_function(capi, "dgbtrf") : NULL;
    lapack_dgbtrs = lapack_dgbtrf ? (dgbtrs_fn)lapack_function(capi, "dgbtrs") : NULL;
    lapack_dpbtrf = lapack_dgbtrs ? (dpbtrf_fn)lapack_function(capi, "dpbtrf") : NULL;
    Py_DECREF(capi);
    if (!lapack_dgetrf || !lapack_dgetrs || !lapack_dgbtrf || !lapack_dgbtrs || !lapack_dpbtrf)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m && PyModule_AddStringConstant(m, "SOURCE_SHA256", SOFTLAYER_KERNEL_SOURCE) != 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
