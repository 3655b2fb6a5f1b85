// The UKF's pieces that need no compile-time size (ukf.hpp): the settings, the scratch arrays, the
// square-root update, the start, and the eigenvalue repair (the one place the core uses Eigen's
// eigensolver).
#include "ukf.hpp"

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

#include "linalg.hpp"

namespace noisesel {

using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

Filter::Filter(const EngineConfig& c, int m_)
    : m(m_), L(2 * m_), p(c.p(m_)), N(4 * m_ + 1), w(unscented_weights(2 * m_, c.ukf_kappa, c.ukf_mu, c.ukf_varsigma)),
      tab(c.ukf_tableau), substeps(c.ukf_substeps), h(c.sensor_period), sqrt_form(c.ukf_form == UkfForm::SquareRoot),
      shared_q(c.ukf_shared_q), zeros(size_t(2 * m_), 0.0) {}

void Scratch::resize(int m, int L, int N, int stages, int p_stages) {
  const size_t LL = size_t(L) * L;
  S.assign(LL, 0.0); A.assign(size_t(N) * m, 0.0); cross.assign(LL, 0.0); ms.assign(L, 0.0); Ps.assign(LL, 0.0);
  newm.assign(L, 0.0); newP.assign(LL, 0.0); am.assign(m, 0.0); av.assign(m, 0.0); acc_hat.assign(m, 0.0);
  acc_var.assign(m, 0.0);
  km.assign(stages, std::vector<double>(L, 0.0)); kP.assign(stages, std::vector<double>(LL, 0.0));
  KQ.assign(p_stages, std::vector<double>(m, 0.0)); KV.assign(p_stages, std::vector<double>(m, 0.0));
  Py.assign(LL, 0.0); PxyT.assign(LL, 0.0); G.assign(LL, 0.0); Kt.assign(LL, 0.0); post.assign(LL, 0.0);
  D.assign(size_t(L) * m, 0.0); rowsum.assign(L, 0.0); rowsum2.assign(L, 0.0);
  dPs.assign(LL, 0.0); Ys.assign(LL, 0.0); Ms.assign(LL, 0.0);
  Gt.assign(4 * LL, 0.0); hv.assign(2 * size_t(L), 0.0);
  qs.assign(m, 0.0); vs.assign(m, 0.0); ts.assign(m, 0.0); nl.assign(m, 0.0); Minv.assign(size_t(m) * m, 0.0);
}

double floor_eigenvalues(double* P, int L, double* floor_used) {
  Eigen::Map<RowMat> Pm(P, L, L);
  RowMat Pa = 0.5 * (Pm + Pm.transpose());
  Eigen::SelfAdjointEigenSolver<RowMat> es(Pa);
  Eigen::VectorXd wv = es.eigenvalues();
  const double wmax = wv.cwiseAbs().maxCoeff();
  const double fl = std::max(1e-12 * std::max(wmax, 1e-300), 1e-300);
  RowMat U = es.eigenvectors();
  RowMat fixed = U * wv.cwiseMax(fl).asDiagonal() * U.transpose();
  fixed = (0.5 * (fixed + fixed.transpose())).eval();
  Pm = fixed;
  *floor_used = fl;
  return wv[0];
}

// the square-root form's update (kernels.sqrt_update): the pre-array [[sqrt R, H S], [0, S]]
// triangularised to [[S_y, 0], [Kbar, S+]]; X+ = X- + Kbar S_y^-1 nu.  False when S_y is singular.
bool sqrt_update(const Filter& f, Scratch& sc, double* ma, double* Sa, const double* yk, const double* R,
                 double* innovation, double* correction, double* hph) {
  const int L = f.L, p = f.p, r = p + L;
  double* G = sc.Gt.data();
  double* z = sc.rowsum.data();
  std::fill(G, G + r * r, 0.0);
  for (int i = 0; i < p; ++i) {
    G[i * r + i] = std::sqrt(R[i]);
    double s = 0.0;
    for (int j = 0; j < L; ++j) {
      G[i * r + p + j] = Sa[i * L + j];
      s += Sa[i * L + j] * Sa[i * L + j];
    }
    hph[i] = s;
  }
  for (int i = 0; i < L; ++i)
    for (int j = 0; j <= i; ++j) G[(p + i) * r + p + j] = Sa[i * L + j];
  tria(G, r, r, sc.hv.data());
  for (int i = 0; i < p; ++i)
    if (!(G[i * r + i] > 0.0)) return false;
  for (int i = 0; i < p; ++i) innovation[i] = yk[i] - ma[i];
  for (int i = 0; i < p; ++i) {  // S_y z = nu
    double s = innovation[i];
    for (int kk = 0; kk < i; ++kk) s -= G[i * r + kk] * z[kk];
    z[i] = s / G[i * r + i];
  }
  for (int l = 0; l < L; ++l) {
    double s = 0.0;
    for (int kk = 0; kk < p; ++kk) s += G[(p + l) * r + kk] * z[kk];
    correction[l] = s;
    ma[l] = ma[l] + s;
    for (int j = 0; j < L; ++j) Sa[l * L + j] = j <= l ? G[(p + l) * r + p + j] : 0.0;
  }
  return true;
}

void initial_covariance(const Filter& f, const double* R0, double ivv, double* cov) {
  const int L = f.L;
  std::fill(cov, cov + size_t(L) * L, 0.0);
  for (int i = 0; i < L; ++i) {
    const double var = i < f.p ? R0[i] : ivv;  // P0, or its factor (CDUKF.initial)
    cov[i * L + i] = f.sqrt_form ? std::sqrt(var) : var;
  }
}

}  // namespace noisesel
