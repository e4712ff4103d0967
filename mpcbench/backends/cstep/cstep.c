/* cstep.c: the whole RTI control step of `rti-daqp` (mpcbench/backends/sqp.py, _solve_rti, with the
 * controller's shift, reference window and fallback of mpcbench/control/controllers.py) in C.
 *
 * Each operation follows the Python reference line by line (same order of floating-point
 * operations where it is cheap to keep), so the closed loops agree to round-off:
 *   reference window -> guess (shift of the previous plan, or the cold start) -> prediction of x_0
 *   -> linearisation (cstep_lin, CasADi-generated) -> feedback with the measured x_0
 *   -> condensing (the stage loop of mpcbench/backends/qp/daqp.py) -> DAQP (a cold solve) -> recovery
 *   -> clip, objective, the next prediction -> the applied thrust (or the fallback).
 * The problem's constants come from cstep_problem.h / cstep_problem.c (generated).
 *
 * No allocation after cstep_create: DAQP's workspace for the condensed QP (whose sizes are fixed at build
 * time) is allocated there once, and each step restores it to its freshly allocated state and forms the
 * QP's LDP in it (daqp_cold_solve): the operations of daqp_quadprog, which the Python wrapper's
 * `daqp.solve` calls, without its per-solve malloc/free (18 heap calls per step before).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cstep.h"
#include "cstep_problem.h"
#include "cstep_casadi.h"
#ifdef CSTEP_HPIPM
/* CSTEP_HPIPM (the rti-hpipm export): the sparse OCP-QP solved by HPIPM's C API through hpipm_ocp.c (the
 * interface of mpcbench/backends/qp/hpipm_c.py, its workspace created once in cstep_create with the index maps
 * the Python path computed: cstep_hpo_* in cstep_problem.c), in place of the condensing and DAQP */
void *hpo_create(int N, int nx, int nu, int nnz_a, const int *a_kind, const int *a_dst, const int *z_kind,
                 const int *z_dst, const int *r_kind, const int *r_dst, int nb, const int *b_stage, const int *b_kind,
                 const int *b_local, const int *nbx, const int *nbu, int nnz_h, const int *h_kind, const int *h_dst,
                 const double *h_val, int mode, const double *dopt, const int *iopt);
int hpo_solve(void *w, const double *aval, const double *qv, const double *beq, const double *lb, const double *ub,
              const double *z0, double *z, double *y, double *info);
void hpo_free(void *w);
#else
#include "api.h"
#include "utils.h" /* daqp_update_ldp */
#endif

#define NX CSTEP_NX
#define NU CSTEP_NU
#define NN CSTEP_N
#define NZ CSTEP_NZ
#define NG CSTEP_NG
#define NXX ((CSTEP_N + 1) * CSTEP_NX) /* states in z */
#define NUU (CSTEP_N * CSTEP_NU)       /* thrusts in z (the condensed variables) */
#define NB CSTEP_NB
#define NBX CSTEP_NBX
#define NBU CSTEP_NBU
#define MQ (NUU + NBX) /* DAQP's constraints: NUU simple bounds, then NBX rows */
#define CSTEP_TWO_PI 6.283185307179586 /* 2 * numpy.pi */
/* kept out of cstep_step: inlined there, GCC's -O3 code for the step made the condensing loops 1.18x slower at
 * N = 20 (paired, benchmarks/export_libs_paired.py), the same code */
#if defined(__GNUC__)
#define CSTEP_NOINLINE __attribute__((noinline))
#else
#define CSTEP_NOINLINE
#endif

typedef struct {
    int has_prev;       /* a plan exists */
    double z[NZ];       /* the plan (scaled) */
    double U[NUU];      /* its thrusts (physical, N x nu) */
} cstep_state;

struct cstep_ws {
    cstep_state st;
    /* RTI's own state (not part of the controller's snapshot) */
    int x2_valid;
    double x1[NX], x2[NX];
    /* parameters */
    double p[CSTEP_NP], pp[CSTEP_NP];
    /* per step */
    double ts[NN + 1], ref[NXX];
    double z[NZ], grad[NZ], g[NG], Jv[CSTEP_NNZ];
    double beq[NG], lb[NB], ub[NB];
    double D[NXX], Fx[NN * NX * NX], Fu[NN * NX * NU];
    double G[NXX * NUU], c[NXX], hG[NUU], w[NXX];
    double zn[NZ];
    /* CasADi work */
    const casadi_real **arg; /* CasADi's argument and result pointer arrays (sz_arg, sz_res) */
    casadi_real **res;
    casadi_int *iw;
    casadi_real *wk;
#ifdef CSTEP_HPIPM
    void *hpo;                /* HPIPM's QP, solution, settings and workspace (hpipm_ocp.c), created once */
    double dz[NZ], y[NG + NB]; /* its step and multipliers */
    double hinfo[5];          /* iterations, residuals */
#else
    double Hc[NUU * NUU], fc[NUU], A[NBX > 0 ? NBX * NUU : 1], bupper[MQ], blower[MQ];
    double du[NUU], lam[MQ > 0 ? MQ : 1];
    int sense[MQ > 0 ? MQ : 1];
    DAQPSettings settings;
    DAQPProblem qp;      /* the condensed QP: n = NUU, m = MQ, ms = NUU, pointers into this struct */
    DAQPWorkspace daqp;  /* DAQP's workspace, allocated once in cstep_create */
    DAQPWorkspace daqp0; /* its state right after allocation (pointers, counters), restored before each solve */
    int daqp_allocated;
#endif
    cstep_info info;
};

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double clipd(double v, double lo, double hi) { /* numpy's clip: max(min(v, hi), lo) order as minimum(maximum) */
    if (v < lo) v = lo;
    if (v > hi) v = hi;
    return v;
}

void cstep_get_dims(cstep_dims *d) {
    d->N = NN;
    d->nx = NX;
    d->nu = NU;
    d->nz = NZ;
    d->ng = NG;
    d->n_model = CSTEP_NPM;
    d->dt = CSTEP_DT;
}

#ifndef CSTEP_HPIPM
/* DAQP's workspace as setup_daqp_main allocates it inside daqp_quadprog for this QP (no soft or binary
 * constraint: sense is all 0; H and f given: Rinv and v). Returns 0, or -1 when out of memory. */
static int daqp_allocate(cstep_ws *ws) {
    DAQPWorkspace *w = &ws->daqp;
    ws->qp = (DAQPProblem){NUU, MQ, NUU, ws->Hc, ws->fc, ws->A, ws->bupper, ws->blower, ws->sense, NULL, 0, 0};
    w->settings = &ws->settings;
    allocate_daqp_workspace(w, NUU, 0);
    allocate_daqp_ldp(w, NUU, MQ, NUU, 1, 1);
    ws->daqp_allocated = 1;
    ws->daqp0 = *w;
    if (!w->lam || !w->lam_star || !w->WS || !w->D || !w->xldl || !w->zldl || !w->L || !w->u || !w->xold ||
        !w->prox_mask || !w->scaling || !w->dupper || !w->dlower || !w->sense || !w->Rinv || !w->v)
        return -1;
    if (MQ > NUU && (!w->M || !w->Mu)) return -1;
    return 0;
}

static void daqp_release(cstep_ws *ws) {
    if (!ws->daqp_allocated) return;
    ws->daqp = ws->daqp0;       /* the pointers as allocated (a solve may swap them among its buffers) */
    ws->daqp.settings = NULL;   /* ours, not DAQP's to free */
    free_daqp_ldp(&ws->daqp);
    free_daqp_workspace(&ws->daqp);
    ws->daqp_allocated = 0;
}

/* daqp_quadprog(res, &ws->qp, &ws->settings) in the workspace allocated once: the same cold solve (the
 * freshly allocated state: zero iterate, empty working set, no proximal directions, unit scaling of the
 * simple bounds; then the LDP formed with setup_daqp_ldp's update mask and daqp_quadprog's init mask, and
 * daqp_solve), without allocating. Nothing carries over from the previous step, as in the Python path. */
CSTEP_NOINLINE static void daqp_cold_solve(cstep_ws *ws, DAQPResult *res) {
    DAQPWorkspace *w = &ws->daqp;
    *w = ws->daqp0;
    memset(w->u, 0, sizeof(c_float) * NUU); /* calloc'd by allocate_daqp_workspace */
    memset(w->prox_mask, 0, sizeof(int) * NUU);
    for (int i = 0; i < NUU; i++) w->scaling[i] = 1.0; /* allocate_daqp_ldp */
    int mask = DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate; /* daqp_quadprog's init mask */
    mask |= DAQP_UPDATE_M | DAQP_UPDATE_d | DAQP_UPDATE_sense | DAQP_UPDATE_Rinv | DAQP_UPDATE_v;
    int flag = daqp_update_ldp(mask, w, &ws->qp);
    if (flag < 0) {
        res->exitflag = flag; /* as daqp_quadprog: a failed set-up writes neither x nor lam */
    } else {
        res->exitflag = 1;
        daqp_solve(res, w);
    }
    /* an elimination of equality constraints (only a state bound with lb == ub, within zero_tol, has one) is
     * the one part of DAQP that allocates in the solve: freed here as daqp_quadprog frees it */
    free_daqp_eq(w);
}
#endif

cstep_ws *cstep_create(void) {
    cstep_ws *ws = (cstep_ws *)calloc(1, sizeof(cstep_ws));
    if (!ws) return NULL;
    casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0, a, r, i, wn;
    cstep_lin_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    cstep_ref_work(&a, &r, &i, &wn);
    if (a > sz_arg) sz_arg = a;
    if (r > sz_res) sz_res = r;
    if (i > sz_iw) sz_iw = i;
    if (wn > sz_w) sz_w = wn;
    ws->arg = (const casadi_real **)calloc((size_t)(sz_arg > 3 ? sz_arg : 3), sizeof(casadi_real *));
    ws->res = (casadi_real **)calloc((size_t)(sz_res > 3 ? sz_res : 3), sizeof(casadi_real *));
    ws->iw = (casadi_int *)calloc((size_t)(sz_iw > 0 ? sz_iw : 1), sizeof(casadi_int));
    ws->wk = (casadi_real *)calloc((size_t)(sz_w > 0 ? sz_w : 1), sizeof(casadi_real));
#ifdef CSTEP_HPIPM
    if (ws->iw && ws->wk && ws->arg && ws->res)
        ws->hpo = hpo_create(CSTEP_HPO_N, CSTEP_HPO_NX, CSTEP_HPO_NU, CSTEP_HPO_NNZ_A, cstep_hpo_a_kind, cstep_hpo_a_dst,
                             cstep_hpo_z_kind, cstep_hpo_z_dst, cstep_hpo_r_kind, cstep_hpo_r_dst, CSTEP_HPO_NB,
                             cstep_hpo_b_stage, cstep_hpo_b_kind, cstep_hpo_b_local, cstep_hpo_nbx, cstep_hpo_nbu,
                             CSTEP_HPO_NNZ_H, cstep_hpo_h_kind, cstep_hpo_h_dst, cstep_hpo_h_val, CSTEP_HPO_MODE,
                             cstep_hpo_dopt, cstep_hpo_iopt);
    if (!ws->iw || !ws->wk || !ws->arg || !ws->res || !ws->hpo) {
#else
    if (!ws->iw || !ws->wk || !ws->arg || !ws->res || daqp_allocate(ws)) {
#endif
        cstep_free(ws);
        return NULL;
    }
    memcpy(ws->p + CSTEP_PM_OFF, cstep_pm_default, sizeof(double) * CSTEP_NPM);
#ifndef CSTEP_HPIPM
    ws->settings.primal_tol = cstep_daqp_real[0];
    ws->settings.dual_tol = cstep_daqp_real[1];
    ws->settings.zero_tol = cstep_daqp_real[2];
    ws->settings.pivot_tol = cstep_daqp_real[3];
    ws->settings.progress_tol = cstep_daqp_real[4];
    ws->settings.cycle_tol = cstep_daqp_int[0];
    ws->settings.iter_limit = cstep_daqp_int[1];
    ws->settings.fval_bound = DAQP_INF;
    ws->settings.eps_prox = cstep_daqp_real[5];
    ws->settings.eta_prox = cstep_daqp_real[6];
    ws->settings.rho_soft = DAQP_DEFAULT_RHO_SOFT;
    ws->settings.rel_subopt = DAQP_DEFAULT_REL_SUBOPT;
    ws->settings.abs_subopt = DAQP_DEFAULT_ABS_SUBOPT;
    ws->settings.sing_tol = cstep_daqp_real[7];
    ws->settings.refactor_tol = cstep_daqp_real[8];
    ws->settings.time_limit = cstep_daqp_real[9];
    ws->settings.w_soft = DAQP_DEFAULT_W_SOFT;
    ws->settings.eq_reduction = DAQP_EQ_REDUCTION_AUTO;
    ws->settings.presolve = 1;
    for (int k = 0; k < MQ; k++) {
        ws->bupper[k] = 1e30;
        ws->blower[k] = -1e30;
    }
#endif
    cstep_reset(ws);
    return ws;
}

void cstep_free(cstep_ws *ws) {
    if (!ws) return;
#ifdef CSTEP_HPIPM
    hpo_free(ws->hpo);
#else
    daqp_release(ws);
#endif
    free(ws->iw);
    free(ws->wk);
    free(ws->arg);
    free(ws->res);
    free(ws);
}

void cstep_reset(cstep_ws *ws) {
    ws->st.has_prev = 0;
    ws->x2_valid = 0;
    memset(&ws->info, 0, sizeof(ws->info));
}

int cstep_set_model(cstep_ws *ws, const double *pm, int n) {
    if (n != CSTEP_NPM) return -1;
    if (n) memcpy(ws->p + CSTEP_PM_OFF, pm, sizeof(double) * (size_t)n);
    return 0;
}

const cstep_info *cstep_last_info(const cstep_ws *ws) { return &ws->info; }
const double *cstep_plan(const cstep_ws *ws) { return ws->st.has_prev ? ws->st.z : NULL; }
const double *cstep_plan_u(const cstep_ws *ws) { return ws->st.has_prev ? ws->st.U : NULL; }
int cstep_state_size(void) { return (int)sizeof(cstep_state); }
void cstep_save_state(const cstep_ws *ws, void *buf) { memcpy(buf, &ws->st, sizeof(cstep_state)); }
void cstep_restore_state(cstep_ws *ws, const void *buf) { memcpy(&ws->st, buf, sizeof(cstep_state)); }

/* OCP.shift: z <- (z_prev * s)[shift_idx], z[:nx] <- x, z /= s, clip (in place on `out`) */
static void shift_plan(const double *zp, const double *x, double *out) {
    for (int i = 0; i < NZ; i++) {
        int j = cstep_shift_idx[i];
        out[i] = zp[j] * cstep_scale_z[j];
    }
    for (int i = 0; i < NX; i++) out[i] = x[i];
    for (int i = 0; i < NZ; i++) out[i] = clipd(out[i] / cstep_scale_z[i], cstep_lbz[i], cstep_ubz[i]);
}

/* the previous thrust plan shifted by one (last row repeated) */
static void shift_u(double *U) {
    memmove(U, U + NU, sizeof(double) * (NUU - NU));
}

int cstep_shift_plan(cstep_ws *ws, const double *x, double *u_out) {
    if (!ws->st.has_prev) return 0;
    shift_u(ws->st.U);
    shift_plan(ws->st.z, x, ws->zn);
    memcpy(ws->st.z, ws->zn, sizeof(ws->zn));
    for (int i = 0; i < NU; i++) u_out[i] = ws->st.U[i];
    return 1;
}

/* reference window at t, yaw shifted by 2 pi k toward the measured yaw (OCP.reference_window) */
static void reference_window(cstep_ws *ws, double t, double psi) {
    for (int i = 0; i <= NN; i++) ws->ts[i] = t + CSTEP_DT * (double)i;
    ws->arg[0] = ws->ts;
    ws->res[0] = ws->ref;
    cstep_ref(ws->arg, ws->res, ws->iw, ws->wk, 0);
    double k = nearbyint((psi - ws->ref[CSTEP_YAW]) / CSTEP_TWO_PI); /* half to even, as Python's round */
    if (k != 0.0) {
        double add = CSTEP_TWO_PI * k;
        for (int i = 0; i <= NN; i++) ws->ref[i * NX + CSTEP_YAW] += add;
    }
}

#ifndef CSTEP_HPIPM
static int map_status(int flag) {
    switch (flag) {
        case 1: return CSTEP_OPTIMAL;
        case 2: return CSTEP_INACCURATE;
        case -1: return CSTEP_INFEASIBLE;
        case -4: return CSTEP_MAX_ITER;
        case -7: return CSTEP_TIME_LIMIT;
        default: return CSTEP_NUMERICAL_ERROR; /* -2, -3, -5, -6 and any unknown flag */
    }
}

/* the stage-loop condensing (daqp.py, Adapter._loop_condense; hard bounds) */
static void condense(cstep_ws *ws) {
    const double *Jv = ws->Jv, *beq = ws->beq;
    double *G = ws->G, *c = ws->c, *D = ws->D, *Fx = ws->Fx, *Fu = ws->Fu;
    for (int i = 0; i < CSTEP_ND; i++) D[cstep_D_idx[i]] = Jv[cstep_D_sel[i]];
    for (int i = 0; i < CSTEP_NFX; i++) Fx[cstep_Fx_idx[i]] = Jv[cstep_Fx_sel[i]];
    for (int i = 0; i < CSTEP_NFU; i++) Fu[cstep_Fu_idx[i]] = Jv[cstep_Fu_sel[i]];
    for (int i = 0; i < NX; i++) c[i] = beq[i] / D[i];
    memset(G, 0, sizeof(double) * NX * NUU);
    for (int k = 0; k < NN; k++) {
        const double *F = Fx + k * NX * NX, *B = Fu + k * NX * NU;
        int lo = (k + 1) * NX, prev = k * NX, kc = k * NU;
        for (int r = 0; r < NX; r++) {
            double d = D[lo + r];
            double *Gr = G + (size_t)(lo + r) * NUU;
            for (int j = 0; j < kc; j++) {
                double s = 0.0;
                for (int m = 0; m < NX; m++) s += F[r * NX + m] * G[(size_t)(prev + m) * NUU + j];
                Gr[j] = s / -d;
            }
            for (int j = 0; j < NU; j++) Gr[kc + j] = -B[r * NU + j] / d;
            for (int j = kc + NU; j < NUU; j++) Gr[j] = 0.0;
            double s = 0.0;
            for (int m = 0; m < NX; m++) s += F[r * NX + m] * c[prev + m];
            c[lo + r] = (beq[lo + r] - s) / d;
        }
    }
    /* Hc = G' diag(hx) G + diag(hu), fc = G' (hx c + q_x) + q_u; row r of G is zero past column (stage) * nu */
    double *Hc = ws->Hc, *fc = ws->fc, *w = ws->w;
    const double *q = ws->grad;
    memset(Hc, 0, sizeof(double) * NUU * NUU);
    for (int j = 0; j < NUU; j++) fc[j] = 0.0;
    for (int r = 0; r < NXX; r++) w[r] = cstep_hx[r] * c[r] + q[r];
    for (int r = NX; r < NXX; r++) {
        int ncol = (r / NX) * NU;
        const double *Gr = G + (size_t)r * NUU;
        double h = cstep_hx[r];
        for (int i = 0; i < ncol; i++) {
            fc[i] += Gr[i] * w[r];
            double a = h * Gr[i];
            if (a == 0.0) continue;
            double *Hrow = Hc + (size_t)i * NUU;
            for (int j = i; j < ncol; j++) Hrow[j] += a * Gr[j];
        }
    }
    for (int i = 0; i < NUU; i++) {
        Hc[(size_t)i * NUU + i] += cstep_hu[i];
        for (int j = 0; j < i; j++) Hc[(size_t)i * NUU + j] = Hc[(size_t)j * NUU + i];
        fc[i] += q[NXX + i];
    }
    const double *lb = ws->lb, *ub = ws->ub;
    for (int i = 0; i < NBX; i++) memcpy(ws->A + (size_t)i * NUU, G + (size_t)cstep_bx[i] * NUU, sizeof(double) * NUU);
    for (int i = 0; i < NBU; i++) {
        ws->bupper[cstep_bu[i]] = ub[NBX + i];
        ws->blower[cstep_bu[i]] = lb[NBX + i];
    }
    for (int i = 0; i < NBX; i++) {
        ws->bupper[NUU + i] = ub[i] - c[cstep_bx[i]];
        ws->blower[NUU + i] = lb[i] - c[cstep_bx[i]];
    }
}
#endif

int cstep_step(cstep_ws *ws, double t, const double *x, double *u_out) {
    double t_start = now_s();
    cstep_info *info = &ws->info;
    double *z = ws->z, *p = ws->p, *pp = ws->pp;
    /* ---- the controller: reference window, parameters, guess ---- */
    reference_window(ws, t, x[CSTEP_YAW]);
    memcpy(p + CSTEP_X0_OFF, x, sizeof(double) * NX);
    memcpy(p + CSTEP_XREF_OFF, ws->ref, sizeof(double) * NXX);
    if (ws->st.has_prev) {
        shift_plan(ws->st.z, x, z);
    } else { /* OCP.initial_guess: x held over the horizon, zero thrust, clipped */
        for (int k = 0; k <= NN; k++)
            for (int i = 0; i < NX; i++) z[k * NX + i] = x[i] / cstep_scale_z[k * NX + i];
        for (int i = NXX; i < NZ; i++) z[i] = 0.0 / cstep_scale_z[i];
        for (int i = 0; i < NZ; i++) z[i] = clipd(z[i], cstep_lbz[i], cstep_ubz[i]);
    }
    /* ---- RTI preparation: the prediction of x_0 ---- */
    memcpy(pp, p, sizeof(double) * CSTEP_NP);
    int pred = ws->x2_valid && memcmp(z + NX, ws->x2, sizeof(double) * NX) == 0;
    if (pred) memcpy(z, ws->x1, sizeof(double) * NX);
    for (int i = 0; i < NX; i++) pp[CSTEP_X0_OFF + i] = z[i] * cstep_scale_z[i];
    double t0 = now_s();
    ws->arg[0] = z;
    ws->arg[1] = pp;
    ws->res[0] = ws->grad;
    ws->res[1] = ws->g;
    ws->res[2] = ws->Jv;
    cstep_lin(ws->arg, ws->res, ws->iw, ws->wk, 0);
    double t_fb = now_s();
    /* ---- feedback: the measured x_0 in the initial-state rows ---- */
    for (int i = 0; i < NG; i++) ws->beq[i] = -ws->g[i];
    for (int i = 0; i < NX; i++) {
        double d0 = p[CSTEP_X0_OFF + i] - pp[CSTEP_X0_OFF + i];
        d0 = d0 * (1.0 / cstep_scale_z[i]);
        ws->beq[i] = ws->beq[i] + d0;
    }
    int crossed = 0;
    for (int i = 0; i < NB; i++) {
        int j = cstep_bounded[i];
        ws->lb[i] = cstep_lbz[j] - z[j];
        ws->ub[i] = cstep_ubz[j] - z[j];
        if (ws->lb[i] > ws->ub[i]) crossed = 1;
    }
    int status = CSTEP_INFEASIBLE, flag = 0, iters = 0;
    double t1 = t_fb, t2 = t_fb;
#ifdef CSTEP_HPIPM
    if (!crossed) { /* the sqp backend's RTI step with the hpipm adapter (interface "c", no primal guess) */
        t1 = now_s();
        flag = hpo_solve(ws->hpo, ws->Jv, ws->grad, ws->beq, ws->lb, ws->ub, NULL, ws->dz, ws->y, ws->hinfo);
        iters = (int)ws->hinfo[0];
        status = flag >= 0 && flag < CSTEP_HPO_NSTATUS ? cstep_hpipm_status[flag] : CSTEP_NUMERICAL_ERROR;
        double fin = 0.0; /* qp.base.finite_status: every entry of the step and the multipliers finite */
        int finite = 1;
        for (int i = 0; i < NZ; i++) finite = finite && isfinite(ws->dz[i]);
        for (int i = 0; i < NG + NB; i++) finite = finite && isfinite(ws->y[i]);
        if ((status == CSTEP_OPTIMAL || status == CSTEP_INACCURATE) && !finite) status = CSTEP_NUMERICAL_ERROR;
        for (int i = 0; i < NZ; i++) ws->zn[i] = z[i] + ws->dz[i];
        for (int i = 0; i < NZ; i++) fin += ws->zn[i];
        if ((status == CSTEP_OPTIMAL || status == CSTEP_INACCURATE) && !isfinite(fin)) status = CSTEP_NUMERICAL_ERROR;
        t2 = now_s();
    }
#else
    if (!crossed) {
        condense(ws);
        t1 = now_s();
        memset(ws->sense, 0, sizeof(ws->sense));
        DAQPResult res = {ws->du, ws->lam, 0, 0, 0, 0, 0, 0, 0};
        daqp_cold_solve(ws, &res);
        flag = res.exitflag;
        iters = res.iter;
        status = map_status(flag);
        /* recovery: dx = G du + c; z_new = z + dz */
        double fin = 0.0;
        for (int r = 0; r < NXX; r++) {
            const double *Gr = ws->G + (size_t)r * NUU;
            double s = 0.0;
            int ncol = (r / NX) * NU;
            for (int j = 0; j < ncol; j++) s += Gr[j] * ws->du[j];
            ws->zn[r] = z[r] + (s + ws->c[r]);
        }
        for (int j = 0; j < NUU; j++) ws->zn[NXX + j] = z[NXX + j] + ws->du[j];
        for (int i = 0; i < NZ; i++) fin += ws->zn[i];
        for (int i = 0; i < MQ; i++) fin += ws->lam[i];
        if ((status == CSTEP_OPTIMAL || status == CSTEP_INACCURATE) && !isfinite(fin)) status = CSTEP_NUMERICAL_ERROR;
        t2 = now_s();
    }
#endif
    int usable = status == CSTEP_OPTIMAL || status == CSTEP_INACCURATE;
    info->status = status;
    info->qp_exitflag = flag;
    info->qp_iterations = iters;
    info->prepared_at = pred;
    info->objective = NAN;
    if (usable) {
        double *zn = ws->zn, obj = 0.0;
        for (int i = 0; i < NZ; i++) zn[i] = clipd(zn[i], cstep_lbz[i], cstep_ubz[i]);
        for (int i = 0; i < NZ; i++) {
            double Z = zn[i] * cstep_scale_z[i];
            double d = i < NXX ? Z - p[CSTEP_XREF_OFF + i] : Z;
            obj += cstep_W[i] * (d * d);
            if (i >= NXX) ws->st.U[i - NXX] = Z;
        }
        info->objective = obj;
        memcpy(ws->x1, zn + NX, sizeof(double) * NX);
        for (int i = 0; i < NX; i++) {
            double X2 = zn[2 * NX + i] * cstep_scale_z[2 * NX + i];
            ws->x2[i] = clipd(X2 / cstep_scale_z[i], cstep_lbz[NX + i], cstep_ubz[NX + i]);
        }
        ws->x2_valid = 1;
        memcpy(ws->st.z, zn, sizeof(double) * NZ);
        ws->st.has_prev = 1;
        for (int i = 0; i < NU; i++) u_out[i] = ws->st.U[i];
        info->fallback = 0;
    } else {
        ws->x2_valid = 0;
        info->fallback = 1;
        if (!cstep_shift_plan(ws, x, u_out))
            for (int i = 0; i < NU; i++) u_out[i] = 0.0;
    }
    double t_end = now_s();
    info->t_prepare = t_fb - t_start;
    info->t_linearize = t_fb - t0;
    info->t_qp_build = t1 - t_fb;
    info->t_qp_solve = t2 - t1;
    info->t_feedback = t_end - t_fb;
    info->t_total = t_end - t_start;
    return status;
}
