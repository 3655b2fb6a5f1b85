// Linear algebra of the core, as the Python engine's kernels (noisesel/model/kernels.py) compute it: the same
// operations on each element, in the same order, so that both round alike.  Row-major arrays.
//
//   cholesky, spd_solve           <- kernels.cholesky, kernels.spd_solve
//   tria, linear_flow, sqrt_rate  <- kernels._tria, kernels.linear_flow, kernels.sqrt_rate (square-root form)
//   combine                       <- integrators.combine (the Runge-Kutta stage sums)
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

namespace noisesel {

// ------------------------------------------------------------------ small helpers
inline double spow(double x, double e) {  // sgn(x)|x|^e, as kernels._spow
  if (x > 0.0) return std::pow(x, e);
  if (x < 0.0) return -std::pow(-x, e);
  return 0.0;
}

inline double sgn(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }

// true when all of x[0 .. size) are finite: x - x is 0 for a finite x and NaN otherwise, and one NaN
// makes the sum NaN (a branch-free loop, where testing each element would branch on each)
inline bool all_finite(const double* x, int size) {
  double acc = 0.0;
  for (int i = 0; i < size; ++i) acc += x[i] - x[i];
  return acc == 0.0;
}

// Sizes known at compile time: the hot kernels below take a template size (LC, PC, SIZE, M_) that is
// either the runtime value's compile-time twin or 0 for "given at run time".  Their bodies are the
// same code either way (the same operations in the same order, so the same rounding); a fixed size
// only lets the compiler unroll the short loops.  Engine::sized dispatches the arms worth it.
template <int C>
constexpr int fixed_or(int runtime) { return C > 0 ? C : runtime; }

// Lower Cholesky factor, column by column, as kernels.cholesky: every element S[i][j] is
// P[i][j] - S[i][0] S[j][0] - ... - S[i][j-1] S[j][j-1], in that order, then its square root (i = j) or
// that over S[j][j].  The entries below a diagonal do not depend on each other, so their sums overlap
// in the pipeline (a row-by-row order would chain them).  False when a pivot is <= 0 or not finite;
// S is then incomplete.
template <int LC = 0>
inline bool cholesky(const double* P, double* S, int L_) {
  const int L = fixed_or<LC>(L_);
  for (int j = 0; j < L; ++j) {
    const double* sj = S + j * L;
    double s = P[j * L + j];
    for (int k = 0; k < j; ++k) s -= sj[k] * sj[k];
    if (!(s > 0.0)) return false;
    const double d = std::sqrt(s);
    S[j * L + j] = d;
    for (int i = j + 1; i < L; ++i) {
      const double* si = S + i * L;
      double x = P[i * L + j];
      for (int k = 0; k < j; ++k) x -= si[k] * sj[k];
      S[i * L + j] = x / d;
    }
    for (int i = 0; i < j; ++i) S[i * L + j] = 0.0;
  }
  return true;
}

// X = A^-1 B for SPD A (p, p) and B (p, L), as kernels.spd_solve
template <int PC = 0, int LC = 0>
inline bool spd_solve(const double* A, const double* B, double* G, double* X, int p_, int L_) {
  const int p = fixed_or<PC>(p_), L = fixed_or<LC>(L_);
  if (!cholesky<PC>(A, G, p)) return false;
  // Every column of X gets exactly kernels.spd_solve's operations in its order; the columns are
  // independent, so the innermost loop runs over them (contiguous rows, vectorizable).
  for (int i = 0; i < p; ++i) {  // forward substitution, G y = b
    double* xi = X + i * L;
    for (int col = 0; col < L; ++col) xi[col] = B[i * L + col];
    for (int k = 0; k < i; ++k) {
      const double g = G[i * p + k];
      const double* xk = X + k * L;
      for (int col = 0; col < L; ++col) xi[col] -= g * xk[col];
    }
    const double gi = G[i * p + i];
    for (int col = 0; col < L; ++col) xi[col] /= gi;
  }
  for (int i = p - 1; i >= 0; --i) {  // back substitution, G^T x = y
    double* xi = X + i * L;
    for (int k = i + 1; k < p; ++k) {
      const double g = G[k * p + i];
      const double* xk = X + k * L;
      for (int col = 0; col < L; ++col) xi[col] -= g * xk[col];
    }
    const double gi = G[i * p + i];
    for (int col = 0; col < L; ++col) xi[col] /= gi;
  }
  return true;
}

// ------------------------------------------------------------------ the square-root form (kernels.py)
// G (r, c), c >= r, row-major, to lower-triangular [T, 0] by Householder reflections from the right,
// with a positive diagonal: T T^T = G G^T from sums of squares only (kernels._tria).  v (c) is scratch.
inline void tria(double* G, int r, int c, double* v) {
  for (int i = 0; i < r; ++i) {
    double nrm = 0.0;
    for (int j = i; j < c; ++j) nrm += G[i * c + j] * G[i * c + j];
    nrm = std::sqrt(nrm);
    if (nrm == 0.0) continue;
    const double alpha = G[i * c + i] > 0.0 ? -nrm : nrm;
    for (int j = i; j < c; ++j) v[j] = G[i * c + j];
    v[i] -= alpha;
    double vv = 0.0;
    for (int j = i; j < c; ++j) vv += v[j] * v[j];
    if (vv == 0.0) continue;
    for (int k = i; k < r; ++k) {
      double s = 0.0;
      for (int j = i; j < c; ++j) s += G[k * c + j] * v[j];
      const double f = 2.0 * s / vv;
      for (int j = i; j < c; ++j) G[k * c + j] -= f * v[j];
    }
    for (int j = i + 1; j < c; ++j) G[i * c + j] = 0.0;  // zero by construction; drop the rounding residue
  }
  for (int i = 0; i < r; ++i)
    if (G[i * c + i] < 0.0)
      for (int k = i; k < r; ++k) G[k * c + i] = -G[k * c + i];
}

// the exact flow over tau of dq/dt = qd with the process noise V (L) in the square-root form
// (kernels.linear_flow): X <- Phi X, S <- tria([Phi S, G]) with G G^T = Q(tau) in closed form per joint.
// mean and S are updated in place; G (L, 2L) and v (2L) are scratch.
inline void linear_flow(double* mean, double* S, const double* Vd, double tau, int L, double* G, double* v) {
  const int m = L / 2, c = 2 * L;
  std::fill(G, G + L * c, 0.0);
  for (int i = 0; i < L; ++i)
    for (int j = 0; j <= i; ++j) G[i * c + j] = S[i * L + j];
  for (int k = 0; k < m; ++k) {
    for (int j = 0; j < L; ++j) G[k * c + j] = G[k * c + j] + tau * G[(m + k) * c + j];
    const double vq = Vd[k], vv = Vd[m + k];
    const double sv = std::sqrt(vv * tau);
    G[k * c + L + k] = std::sqrt(vq * tau + vv * tau * tau * tau / 12.0);
    G[k * c + L + m + k] = 0.5 * tau * sv;
    G[(m + k) * c + L + m + k] = sv;
  }
  tria(G, L, c, v);
  for (int k = 0; k < m; ++k) mean[k] = mean[k] + tau * mean[m + k];
  for (int i = 0; i < L; ++i)
    for (int j = 0; j < L; ++j) S[i * L + j] = j <= i ? G[i * c + j] : 0.0;
}

// Sarkka's square-root rate dS = S Phi(S^-1 dP S^-T) (kernels.sqrt_rate); Y, M (L, L) are scratch.
inline void sqrt_rate(const double* S, const double* dP, double* dS, int L, double* Y, double* M) {
  for (int col = 0; col < L; ++col)  // Y = S^-1 dP
    for (int i = 0; i < L; ++i) {
      double s = dP[i * L + col];
      for (int k = 0; k < i; ++k) s -= S[i * L + k] * Y[k * L + col];
      Y[i * L + col] = s / S[i * L + i];
    }
  for (int col = 0; col < L; ++col)  // M = S^-1 Y^T
    for (int i = 0; i < L; ++i) {
      double s = Y[col * L + i];
      for (int k = 0; k < i; ++k) s -= S[i * L + k] * M[k * L + col];
      M[i * L + col] = s / S[i * L + i];
    }
  for (int i = 0; i < L; ++i) {  // S Phi(M): M's lower triangle, its diagonal halved
    for (int j = 0; j <= i; ++j) {
      double s = 0.0;
      for (int k = j; k <= i; ++k) {
        const double phi = k == j ? 0.5 * M[k * L + j] : M[k * L + j];
        s += S[i * L + k] * phi;
      }
      dS[i * L + j] = s;
    }
    for (int j = i + 1; j < L; ++j) dS[i * L + j] = 0.0;
  }
}

// y + dt sum_s c_s k_s (integrators.combine), per element with its operations in its order: acc = k_s0 c_s0,
// then acc + k_s c_s over the nonzero coefficients, then y + dt acc.  The stages are the outer loop, the
// elements the inner one (contiguous, vectorizable), with out as the accumulator (out never aliases y
// or a stage).  coeffs: count of them, read with the given stride (a tableau's row or its b).
template <int SIZE = 0>
inline void combine(const double* y, int size_, double dt, const double* coeffs, int count,
                    const std::vector<std::vector<double>>& ks, double* out) {
  const int size = fixed_or<SIZE>(size_);
  bool any = false;
  for (int s = 0; s < count; ++s) {
    const double cf = coeffs[s];
    if (cf == 0.0) continue;
    const double* k = ks[size_t(s)].data();
    if (!any)
      for (int i = 0; i < size; ++i) out[i] = k[i] * cf;
    else
      for (int i = 0; i < size; ++i) out[i] = out[i] + k[i] * cf;
    any = true;
  }
  if (any)
    for (int i = 0; i < size; ++i) out[i] = y[i] + dt * out[i];
  else
    std::copy(y, y + size, out);
}

}  // namespace noisesel
