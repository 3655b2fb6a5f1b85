// The UKF's templates (ukf.hpp), included by the kernels_m<M>.cpp files that instantiate them.
#pragma once

#include <algorithm>
#include <cmath>

#include "linalg.hpp"
#include "ukf.hpp"

namespace noisesel {

namespace detail {

// Factor P (LLT) into S; on failure repair P as safe_cholesky does and record the event.
// Returns false if the covariance is not finite (a divergence).
template <int M>
bool factor(const Filter& f, Events& ev, int agent, double* P, double* S, double t) {
  const int L = 2 * fixed_or<M>(f.m);
  if (!all_finite(P, L * L)) return false;
  if (cholesky<2 * M>(P, S, L)) return true;
  double fl = 0.0;
  const double smallest = floor_eigenvalues(P, L, &fl);
  ev.push({EventKind::CovarianceRepaired, agent, t, smallest});
  if (!cholesky(P, S, L)) {  // the floor makes this unreachable, as in ukf.safe_cholesky
    for (int i = 0; i < L; ++i) P[i * L + i] += fl;
    cholesky(P, S, L);
  }
  return true;
}

// eqs. (8)-(9) at one stage (CDUKF._derivatives: sigma_inputs + ABA of every sigma point +
// accel_moments): dm (L), dP (L, L), the acceleration's mean am (m) and variance av (m).
template <int M>
bool derivatives(const Filter& f, dyn::Data& d, Scratch& sc, Events& ev, int agent, const double* ma, double* Pa,
                 const double* tau_a, const double* Va, double* dm, double* dP, double* am, double* av, double t) {
  const int m = fixed_or<M>(f.m), L = 2 * m, N = 2 * L + 1;
  const double c = f.w.spread, w = f.w.weight, wc0 = f.w.central_cov;
  std::vector<double>& A = sc.A;
  std::vector<double>& cross = sc.cross;
  // the covariance form factors P; the square-root form carries the factor, and its rate here is the
  // acceleration's part alone, which does not read P (CDUKF._sqrt_derivatives with full = False)
  const double* S = sc.S.data();
  const double* P = Pa;
  if (f.sqrt_form) {
    if (!all_finite(Pa, L * L)) return false;
    S = Pa;
  } else if (!factor<M>(f, ev, agent, Pa, sc.S.data(), t)) {
    return false;
  }
  double* qs = sc.qs.data();
  double* vs = sc.vs.data();
  const double* ts = tau_a;
  // The sigma points along the velocity columns of the lower-triangular factor (j >= m), and the
  // central point, share the mean's q: their accelerations use one M^-1(q) and one RNEA each,
  // a = M^-1 (tau - (C v + g)), which is exactly what ABA computes (an exact saving).  M^-1 comes
  // from an ABA workspace at the mean (computeMinverse after ABA, which the Pinocchio library holds
  // compiled): bit for bit computeMinverse(q), whose own instantiation would cost the build minutes.
  if (f.shared_q) {
    dyn::aba(d, ma, ma + m, ts, sc.nl.data());  // its accelerations are not used
    dyn::minv_after_aba(d, sc.Minv.data());
  }
  for (int i = 0; i < N; ++i) {
    const int j = i == 0 ? -1 : (i <= L ? i - 1 : i - 1 - L);
    const double sign = i <= L ? 1.0 : -1.0;
    const bool same_q = f.shared_q && (j < 0 || j >= m);
    for (int kk = 0; kk < m; ++kk) {
      qs[kk] = j < 0 ? ma[kk] : ma[kk] + sign * (c * S[kk * L + j]);
      vs[kk] = j < 0 ? ma[m + kk] : ma[m + kk] + sign * (c * S[(m + kk) * L + j]);
    }
    if (same_q) {
      dyn::nle(d, qs, vs, sc.nl.data());
      // M^-1 (tau - nle), each row summed in index order as kernels.minv_accelerations; Minv is
      // exactly symmetric (mirrored), so the innermost loop reads its row jj contiguously
      double* ai = &A[size_t(i) * m];
      const double* minv = sc.Minv.data();
      for (int kk = 0; kk < m; ++kk) ai[kk] = 0.0;
      for (int jj = 0; jj < m; ++jj) {
        const double rj = ts[jj] - sc.nl[size_t(jj)];
        const double* row = minv + jj * m;
        for (int kk = 0; kk < m; ++kk) ai[kk] += row[kk] * rj;
      }
    } else {
      dyn::aba(d, qs, vs, ts, &A[size_t(i) * m]);
    }
  }
  const double inv2c = 0.5 / c;
  for (int kk = 0; kk < m; ++kk) {
    const double a0 = A[size_t(kk)];
    double s = 0.0;
    for (int j = 0; j < L; ++j) s += (A[size_t(1 + j) * m + kk] - a0) + (A[size_t(1 + L + j) * m + kk] - a0);
    const double abar = a0 + w * s;
    am[kk] = abar;
    const double d0 = a0 - abar;
    double var = wc0 * d0 * d0;
    for (int j = 0; j < L; ++j) {
      const double dpos = A[size_t(1 + j) * m + kk] - abar, dneg = A[size_t(1 + L + j) * m + kk] - abar;
      var += w * (dpos * dpos + dneg * dneg);
    }
    av[kk] = var > 0.0 ? var : 0.0;
    dm[kk] = f.sqrt_form ? 0.0 : ma[m + kk];  // the square-root form's linear_flow takes dq/dt = qd
    dm[m + kk] = abar;
  }
  // the differences of opposite sigma points, once; then each sum in j order as kernels.accel_moments
  std::vector<double>& D = sc.D;
  for (int j = 0; j < L; ++j)
    for (int kk = 0; kk < m; ++kk) D[size_t(j) * m + kk] = A[size_t(1 + j) * m + kk] - A[size_t(1 + L + j) * m + kk];
  double* acc = sc.rowsum.data();
  for (int l = 0; l < L; ++l) {
    for (int kk = 0; kk < m; ++kk) {
      cross[size_t(l) * L + kk] = f.sqrt_form ? 0.0 : P[l * L + m + kk];
      acc[kk] = 0.0;
    }
    for (int j = 0; j <= l; ++j) {  // S is lower triangular: the terms j > l are exact zeros
      const double slj = S[l * L + j];
      const double* dj = &D[size_t(j) * m];
      for (int kk = 0; kk < m; ++kk) acc[kk] += slj * dj[kk];
    }
    for (int kk = 0; kk < m; ++kk) cross[size_t(l) * L + m + kk] = inv2c * acc[kk];
  }
  double* out = f.sqrt_form ? sc.dPs.data() : dP;
  for (int i = 0; i < L; ++i) {
    for (int j = 0; j < L; ++j) out[i * L + j] = cross[size_t(i) * L + j] + cross[size_t(j) * L + i];
    out[i * L + i] += Va[i];
  }
  if (f.sqrt_form) sqrt_rate(S, out, dP, L, sc.Ys.data(), sc.Ms.data());
  return true;
}

}  // namespace detail

template <int M>
bool predict(const Filter& f, dyn::Data& d, Scratch& sc, Events& ev, const AgentFilter& a, double t) {
  const int m = fixed_or<M>(f.m), L = 2 * m;
  double* ma = a.mean;
  double* Pa = a.cov;
  const double dt = f.h / f.substeps;
  const int stages = f.tab.stages();
  std::vector<double>& acc_hat = sc.acc_hat;
  std::vector<double>& acc_var = sc.acc_var;
  std::fill(acc_hat.begin(), acc_hat.end(), 0.0);
  std::fill(acc_var.begin(), acc_var.end(), 0.0);
  // the square-root form: Strang splitting, the linear part (dq/dt = qd and the process noise) taken
  // exactly for half an interval before and after the acceleration's sigma-point rate (CDUKF.predict)
  const double* Vrate = f.sqrt_form ? f.zeros.data() : a.V;
  const double half = 0.5 * dt;
  for (int sub = 0; sub < f.substeps; ++sub) {
    const double t0 = t + sub * dt;
    if (f.sqrt_form) linear_flow(ma, Pa, a.V, half, L, sc.Gt.data(), sc.hv.data());
    for (int s = 0; s < stages; ++s) {
      if (s == 0) {
        std::copy(ma, ma + L, sc.ms.begin());
        std::copy(Pa, Pa + L * L, sc.Ps.begin());
      } else {
        const double* row = &f.tab.a[size_t(s) * stages];
        combine<2 * M>(ma, L, dt, row, s, sc.km, sc.ms.data());
        combine<4 * M * M>(Pa, L * L, dt, row, s, sc.kP, sc.Ps.data());
      }
      // a repair changes only this stage's copy (as CDUKF._derivatives rebinds its local cov)
      if (!detail::derivatives<M>(f, d, sc, ev, a.agent, sc.ms.data(), sc.Ps.data(), a.tau, Vrate,
                                  sc.km[size_t(s)].data(), sc.kP[size_t(s)].data(), sc.am.data(), sc.av.data(), t0))
        return false;
      const double wgt = f.tab.b[size_t(s)] / f.substeps;
      for (int kk = 0; kk < m; ++kk) {
        acc_hat[size_t(kk)] += wgt * sc.am[size_t(kk)];
        acc_var[size_t(kk)] += wgt * sc.av[size_t(kk)];
      }
    }
    combine<2 * M>(ma, L, dt, f.tab.b.data(), stages, sc.km, sc.newm.data());
    combine<4 * M * M>(Pa, L * L, dt, f.tab.b.data(), stages, sc.kP, sc.newP.data());
    std::copy(sc.newm.begin(), sc.newm.end(), ma);
    std::copy(sc.newP.begin(), sc.newP.end(), Pa);
    if (f.sqrt_form) linear_flow(ma, Pa, a.V, half, L, sc.Gt.data(), sc.hv.data());
  }
  for (int kk = 0; kk < m; ++kk) {
    a.qdd_hat[kk] = acc_hat[size_t(kk)];
    a.qdd_var[kk] = acc_var[size_t(kk)];
  }
  return true;
}

template <int M, int P>
bool update(const Filter& f, Scratch& sc, double* ma, double* Pa, const double* yk, const double* R,
            double* innovation, double* correction, double* hph) {
  const int L = 2 * fixed_or<M>(f.m), p = fixed_or<P>(f.p);
  double* Py = sc.Py.data();
  double* PxyT = sc.PxyT.data();
  double* Kt = sc.Kt.data();
  for (int i = 0; i < p; ++i)
    for (int j = 0; j < p; ++j) Py[i * p + j] = Pa[i * L + j];
  for (int i = 0; i < p; ++i) {
    Py[i * p + i] += R[i];
    hph[i] = Pa[i * L + i];
  }
  for (int i = 0; i < p; ++i)  // Pxy = P[:, :p], so Pxy^T[i, l] = P[l, i]
    for (int l = 0; l < L; ++l) PxyT[i * L + l] = Pa[l * L + i];
  if (!spd_solve<P, 2 * M>(Py, PxyT, sc.G.data(), Kt, p, L)) return false;  // Py K^T = Pxy^T
  for (int i = 0; i < p; ++i) innovation[i] = yk[i] - ma[i];
  for (int l = 0; l < L; ++l) {
    double s = 0.0;
    for (int i = 0; i < p; ++i) s += Kt[i * L + l] * innovation[i];
    correction[l] = s;
    ma[l] = ma[l] + s;
  }
  // P+[i, j] = P-[i, j] - (sum_k Kt[k, i] P-[j, k] + sum_k Kt[k, j] P-[i, k]) / 2 for j >= i, each sum
  // in k order as kernels.linear_update; the innermost loop runs over j (PxyT holds P-[:, :p]^T).
  double* post = sc.post.data();
  double* s1 = sc.rowsum.data();
  double* s2 = sc.rowsum2.data();
  for (int i = 0; i < L; ++i) {
    for (int j = i; j < L; ++j) s1[j] = s2[j] = 0.0;
    for (int kk = 0; kk < p; ++kk) {
      const double ki = Kt[kk * L + i], pik = Pa[i * L + kk];
      const double* pk = PxyT + kk * L;  // P-[j, kk] for every j
      const double* kk_row = Kt + kk * L;
      for (int j = i; j < L; ++j) {
        s1[j] += ki * pk[j];
        s2[j] += kk_row[j] * pik;
      }
    }
    for (int j = i; j < L; ++j) {
      const double val = Pa[i * L + j] - 0.5 * (s1[j] + s2[j]);
      post[i * L + j] = val;
      post[j * L + i] = val;
    }
  }
  std::copy(post, post + L * L, Pa);
  return true;
}

}  // namespace noisesel
