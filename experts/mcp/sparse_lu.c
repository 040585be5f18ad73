/* Sparse LU for the Newton systems of experts.mcp: see experts/mcp/lu.py for the method and its sources.
 *
 * Factorisation: left-looking LU with threshold partial pivoting (Gilbert & Peierls, SIAM J. Sci. Stat. Comput.
 * 9(5), 1988), written after cs_lu of CSparse (Davis, "Direct Methods for Sparse Linear Systems", SIAM 2006).
 * Refactorisation: the numeric LU with the pivot order and the patterns of the last factorisation (as KLU's
 * klu_refactor). If every pivot still passes the factorisation's threshold (pivot_tol times its column's largest
 * candidate) the refactorisation is a threshold-pivoting LU of the new matrix and is used as it is. If some pivot
 * lies between static_tol and pivot_tol of its column, it is used only if the solution's normwise backward error is
 * at most `accept` after at most one step of iterative refinement (static pivoting with refinement, Li & Demmel
 * 1998). Otherwise the matrix is factorised afresh.
 */
#include <float.h>
#include <limits.h>
#include <math.h>

typedef struct {
    int n, cap;              /* order; capacity of Li/Lx and Ui/Ux */
    const int *Ap, *Ai, *q;  /* CSC pattern of A; column order */
    const double *Ax;        /* values of A (bound by the caller, read at every call) */
    double pivot_tol;        /* factorisation: keep the diagonal as pivot if |a_kk| >= pivot_tol * column max */
    double static_tol;       /* refactorisation: reject a pivot below static_tol * column max */
    double accept;           /* largest accepted normwise backward error of a refactorised solve */
    int valid;               /* whether L, U, pinv hold a factorisation of this pattern */
    int *Lp, *Li, *Up, *Ui, *pinv, *xi, *mark;
    double *Lx, *Ux, *x, *r, *b0;
    int lnz, unz, stamp, n_factor, n_refactor, n_refine;
} lu_t;

/* Depth-first search from node j in the graph of L; pushes the reached nodes onto xi[top..n) in topological order
 * (cs_reach and cs_dfs of CSparse, with a stamp array for the marks). */
static int reach_dfs(lu_t *f, int j, int top, int *pstack) {
    int head = 0, *xi = f->xi, *mark = f->mark, stamp = f->stamp;
    const int *Lp = f->Lp, *Li = f->Li, *pinv = f->pinv;
    xi[0] = j;
    while (head >= 0) {
        int node = xi[head], column = pinv[node], p, end, done = 1;
        if (mark[node] != stamp) {
            mark[node] = stamp;
            pstack[head] = column < 0 ? 0 : Lp[column];
        }
        end = column < 0 ? 0 : Lp[column + 1];
        for (p = pstack[head]; p < end; p++) {
            int i = Li[p];
            if (mark[i] == stamp) continue;
            pstack[head] = p;
            xi[++head] = i;
            done = 0;
            break;
        }
        if (done) {
            head--;
            xi[--top] = node;
        }
    }
    return top;
}

static void next_stamp(lu_t *f) {
    if (f->stamp == INT_MAX) {
        int i;
        for (i = 0; i < f->n; i++) f->mark[i] = 0;
        f->stamp = 0;
    }
    f->stamp++;
}

/* Factorise A(:, q) = P^T L U with threshold partial pivoting: the pivot of column k is the diagonal row q[k] if
 * it is a candidate with |x| >= pivot_tol * (largest candidate), else the largest candidate.
 * Returns 0, 1 (singular or not finite) or 2 (capacity too small). */
static int factor(lu_t *f) {
    const int n = f->n, *Ap = f->Ap, *Ai = f->Ai;
    const double *Ax = f->Ax;
    int *Lp = f->Lp, *Li = f->Li, *Up = f->Up, *Ui = f->Ui, *pinv = f->pinv, *xi = f->xi;
    double *Lx = f->Lx, *Ux = f->Ux, *x = f->x;
    int lnz = 0, unz = 0, k, p;
    f->valid = 0;
    f->n_factor++;
    for (k = 0; k < n; k++) pinv[k] = -1;
    for (k = 0; k < n; k++) {
        int col = f->q[k], top = n, ipiv = -1, px;
        double a = -1.0, pivot;
        if (lnz + n > f->cap || unz + n > f->cap) return 2;
        Lp[k] = lnz;
        Up[k] = unz;
        /* x = L \ A(:, col) on the reach of A(:, col) in the graph of L */
        next_stamp(f);
        for (p = Ap[col]; p < Ap[col + 1]; p++)
            if (f->mark[Ai[p]] != f->stamp) top = reach_dfs(f, Ai[p], top, xi + n);
        for (p = top; p < n; p++) x[xi[p]] = 0.0;
        for (p = Ap[col]; p < Ap[col + 1]; p++) x[Ai[p]] = Ax[p];
        for (px = top; px < n; px++) {
            int j = xi[px], J = pinv[j], end;
            double xj;
            if (J < 0) continue;
            xj = x[j];
            if (xj == 0.0) continue;
            for (p = Lp[J] + 1, end = Lp[J + 1]; p < end; p++) x[Li[p]] -= Lx[p] * xj;
        }
        for (p = top; p < n; p++) {
            int i = xi[p];
            if (pinv[i] < 0) {
                double t = fabs(x[i]);
                if (t > a) {
                    a = t;
                    ipiv = i;
                }
            } else {
                Ui[unz] = pinv[i];
                Ux[unz++] = x[i];
            }
        }
        if (ipiv < 0 || !(a > 0.0) || !isfinite(a)) {
            for (p = top; p < n; p++) x[xi[p]] = 0.0;
            return 1;
        }
        if (pinv[col] < 0 && fabs(x[col]) >= a * f->pivot_tol) ipiv = col;
        pivot = x[ipiv];
        Ui[unz] = k;
        Ux[unz++] = pivot;
        pinv[ipiv] = k;
        Li[lnz] = ipiv;
        Lx[lnz++] = 1.0;
        for (p = top; p < n; p++) {
            int i = xi[p];
            if (pinv[i] < 0) {
                Li[lnz] = i;
                Lx[lnz++] = x[i] / pivot;
            }
            x[i] = 0.0;
        }
    }
    Lp[n] = lnz;
    Up[n] = unz;
    for (p = 0; p < lnz; p++) Li[p] = pinv[Li[p]];
    f->lnz = lnz;
    f->unz = unz;
    f->valid = 1;
    return 0;
}

/* Numeric refactorisation with the last pivot order and patterns. Returns 0 if every pivot passes pivot_tol,
 * 2 if some pivot only passes static_tol, and 1 if a pivot is rejected. */
static int refactor(lu_t *f) {
    const int n = f->n, *Ap = f->Ap, *Ai = f->Ai, *Lp = f->Lp, *Li = f->Li, *Up = f->Up, *Ui = f->Ui;
    const int *pinv = f->pinv, *q = f->q;
    const double *Ax = f->Ax;
    double *Lx = f->Lx, *Ux = f->Ux, *x = f->x;
    int k, p, pl, weak = 0;
    f->n_refactor++;
    for (k = 0; k < n; k++) {
        int col = q[k], uend = Up[k + 1] - 1, lend = Lp[k + 1];
        double pivot, a = 0.0;
        for (p = Ap[col]; p < Ap[col + 1]; p++) x[pinv[Ai[p]]] = Ax[p];
        /* the U pattern is stored in the topological order of the elimination */
        for (p = Up[k]; p < uend; p++) {
            int j = Ui[p];
            double xj = x[j];
            Ux[p] = xj;
            x[j] = 0.0;
            if (xj == 0.0) continue; /* a numerical zero (e.g. the row of an inactive constraint) updates nothing */
            for (pl = Lp[j] + 1; pl < Lp[j + 1]; pl++) x[Li[pl]] -= Lx[pl] * xj;
        }
        pivot = x[k];
        x[k] = 0.0;
        Ux[uend] = pivot;
        for (pl = Lp[k] + 1; pl < lend; pl++) {
            double t = fabs(x[Li[pl]]);
            if (!(t <= a) && a == a) a = t; /* a NaN, once seen, stays */
        }
        if (!(fabs(pivot) > 0.0) || !isfinite(a) || fabs(pivot) < f->static_tol * a) {
            for (p = 0; p < n; p++) x[p] = 0.0;
            f->valid = 0;
            return 1;
        }
        weak |= fabs(pivot) < f->pivot_tol * a;
        for (pl = Lp[k] + 1; pl < lend; pl++) {
            int i = Li[pl];
            Lx[pl] = x[i] / pivot;
            x[i] = 0.0;
        }
    }
    return weak ? 2 : 0;
}

/* b <- (LU)^{-1} b in the original ordering. */
static void lu_apply(lu_t *f, double *b) {
    const int n = f->n, *Lp = f->Lp, *Li = f->Li, *Up = f->Up, *Ui = f->Ui;
    const double *Lx = f->Lx, *Ux = f->Ux;
    double *x = f->x;
    int i, j, p;
    for (i = 0; i < n; i++) x[f->pinv[i]] = b[i];
    for (j = 0; j < n; j++) {
        double xj = x[j];
        if (xj == 0.0) continue;
        for (p = Lp[j] + 1; p < Lp[j + 1]; p++) x[Li[p]] -= Lx[p] * xj;
    }
    for (j = n - 1; j >= 0; j--) {
        double xj = x[j] / Ux[Up[j + 1] - 1];
        x[j] = xj;
        if (xj == 0.0) continue;
        for (p = Up[j]; p < Up[j + 1] - 1; p++) x[Ui[p]] -= Ux[p] * xj;
    }
    for (j = 0; j < n; j++) {
        b[f->q[j]] = x[j];
        x[j] = 0.0;
    }
}

/* r = b0 - A x; returns the normwise backward error ||r|| / (||A|| ||x|| + ||b0||) in the inf-norms. */
static double backward_error(lu_t *f, const double *x) {
    const int n = f->n, *Ap = f->Ap, *Ai = f->Ai;
    const double *Ax = f->Ax;
    double *r = f->r, *rowsum = f->x, rnorm = 0.0, anorm = 0.0, xnorm = 0.0, bnorm = 0.0;
    int i, j, p;
    for (i = 0; i < n; i++) {
        r[i] = f->b0[i];
        rowsum[i] = 0.0;
    }
    for (j = 0; j < n; j++) {
        double xj = x[j];
        if (!(fabs(xj) <= xnorm) && xnorm == xnorm) xnorm = fabs(xj);
        for (p = Ap[j]; p < Ap[j + 1]; p++) {
            r[Ai[p]] -= Ax[p] * xj;
            rowsum[Ai[p]] += fabs(Ax[p]);
        }
    }
    for (i = 0; i < n; i++) {
        if (!(fabs(r[i]) <= rnorm) && rnorm == rnorm) rnorm = fabs(r[i]);
        if (rowsum[i] > anorm) anorm = rowsum[i];
        if (fabs(f->b0[i]) > bnorm) bnorm = fabs(f->b0[i]);
        rowsum[i] = 0.0;
    }
    if (!isfinite(xnorm) || !isfinite(rnorm)) return INFINITY;
    return rnorm == 0.0 ? 0.0 : rnorm / (anorm * xnorm + bnorm);
}

/* Solve with the current factors and one step of iterative refinement if needed; returns the backward error. */
static double solve_refined(lu_t *f, double *b) {
    int i;
    double error;
    lu_apply(f, b);
    error = backward_error(f, b);
    if (error <= f->accept) return error;
    f->n_refine++;
    lu_apply(f, f->r);
    for (i = 0; i < f->n; i++) b[i] += f->r[i];
    return backward_error(f, b);
}

/* b <- A^{-1} b: refactorise with the last pivots if they hold, else factorise.
 * Returns 0 (solved), 1 (singular or not finite) or 2 (capacity of the factors too small). */
int lu_solve(lu_t *f, double *b) {
    int i, status;
    /* A matrix with a NaN or an infinity fails here: the eliminations skip exact zeros, so such an entry could
     * otherwise meet only zeros (NaN * 0 is never formed) and leave a finite, meaningless solution. */
    for (i = 0; i < f->Ap[f->n]; i++)
        if (!(fabs(f->Ax[i]) <= DBL_MAX)) return 1;
    for (i = 0; i < f->n; i++) f->b0[i] = b[i];
    if (f->valid) {
        status = refactor(f);
        if (status == 0) { /* a threshold-pivoting LU of the new matrix, like a factorisation */
            lu_apply(f, b);
            for (i = 0; i < f->n; i++)
                if (!isfinite(b[i])) return 1;
            return 0;
        }
        if (status == 2) {
            if (solve_refined(f, b) <= f->accept) return 0;
            for (i = 0; i < f->n; i++) b[i] = f->b0[i];
        }
    }
    status = factor(f);
    if (status != 0) return status;
    return isfinite(solve_refined(f, b)) ? 0 : 1;
}
