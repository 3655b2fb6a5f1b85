// noisesel's compiled simulation core: the Python engine's design, in C++17 over Pinocchio.
//
// This header is the core itself; two front ends include it: the Python extension module
// (core.cpp, nanobind) and the native follower-controller FMU (fmu/native/noisesel_fmu.cpp).
// Neither adds numerics of its own.
//
// The Python engine is the reference (noisesel/sim.py and the modules it calls); this file
// mirrors it function by function, in the same order of floating-point operations where it
// can, and tests/test_native.py holds the two together.  Sections and their Python twins:
//
//   ukf      sigma_inputs, accel_moments, linear_update, repair   <- noisesel/kernels.py, ukf.py
//   noise    iw_step, iw_estimate                                 <- noisesel/kernels.py, noise.py
//   control  reselect, law                                        <- noisesel/kernels.py, selection.py
//   rk       combine (y + dt sum_s c_s k_s)                       <- noisesel/integrators.py
//   Engine   one chunk of simulation steps for all agents         <- noisesel/sim.py Scenario._run
//
// Shapes (row-major, agent on the leading axis): n local agents (the filters this engine runs),
// n_net agents in the network (n_net = n in a simulation, 1 local agent of n_net in an FMU),
// m joints, L = 2m states, p measured channels (L or m), N = 2L + 1 sigma points.
//
// Dynamics are Pinocchio's own algorithms: aba (forward), rnea (inverse) and computeMinverse.
// Nothing here re-implements rigid-body dynamics.
#pragma once

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/serialization/model.hpp>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace noisesel {

using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXd;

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

struct Scratch {  // per-thread work arrays: nothing is allocated in the hot loop
  std::vector<double> S, A, cross, ms, Ps, newm, newP, am, av, acc_hat, acc_var;
  std::vector<std::vector<double>> km, kP, KQ, KV;  // filter stages; plant stages
  std::vector<double> Py, PxyT, G, Kt, post;        // the update
  std::vector<double> D, rowsum, rowsum2;            // opposite-point differences; row sums
  std::vector<double> dPs, Ys, Ms, Gt, hv;  // the square-root form
  Vec qs, vs, ts, zero, rhs, acc;
  Mat Minv;
  void resize(int m, int L, int N, int stages, int p_stages) {
    S.assign(L * L, 0.0); A.assign(N * m, 0.0); cross.assign(L * L, 0.0); ms.assign(L, 0.0); Ps.assign(L * L, 0.0);
    newm.assign(L, 0.0); newP.assign(L * L, 0.0); am.assign(m, 0.0); av.assign(m, 0.0); acc_hat.assign(m, 0.0);
    acc_var.assign(m, 0.0);
    km.assign(stages, std::vector<double>(L, 0.0)); kP.assign(stages, std::vector<double>(L * L, 0.0));
    KQ.assign(p_stages, std::vector<double>(m, 0.0)); KV.assign(p_stages, std::vector<double>(m, 0.0));
    Py.assign(L * L, 0.0); PxyT.assign(L * L, 0.0); G.assign(L * L, 0.0); Kt.assign(L * L, 0.0); post.assign(L * L, 0.0);
    D.assign(L * m, 0.0); rowsum.assign(L, 0.0); rowsum2.assign(L, 0.0);
    dPs.assign(L * L, 0.0); Ys.assign(L * L, 0.0); Ms.assign(L * L, 0.0);
    Gt.assign(4 * L * L, 0.0); hv.assign(2 * L, 0.0);
    qs.setZero(m); vs.setZero(m); ts.setZero(m); zero.setZero(m); rhs.setZero(m); acc.setZero(m); Minv.setZero(m, m);
  }
};

struct Event {  // a numerical warning or a divergence, reported to Python
  int kind;     // 0: covariance repaired, 1: covariance not finite, 2: innovation singular,
                // 3: prior covariance not finite, 4: plant state not finite
  int agent;    // 0-based
  double t;
  double value; // smallest eigenvalue for a repair
};

// ------------------------------------------------------------------ inverse-Wishart (noise.py)
struct IW {
  int memory = 0;          // 0 cumulative, 1 window, 2 forgetting
  double lam = 0.0;        // forgetting factor
  double p = 1.0, floor_ = 1e-12;
  bool bias_correction = false;
  int N = 1;               // window length
  int n = 0, d = 0;
  std::vector<double> shape, scale, bias, ring, ring_bias, prior;  // (n) (n,d) (n,d) (N,n,d) (N,n,d) (n,d)
  int head = 0, filled = 0;

  // eqs. (11)-(12) on the diagonal for one sample per agent (kernels.iw_step)
  void step(const double* sample, const double* bias_in) {
    if (memory == 0) {
      for (int a = 0; a < n; ++a) {
        shape[a] += 1.0;
        for (int k = 0; k < d; ++k) {
          scale[a * d + k] += sample[a * d + k] * sample[a * d + k];
          bias[a * d + k] += bias_in[a * d + k];
        }
      }
      return;
    }
    if (memory == 2) {
      for (int a = 0; a < n; ++a) {
        shape[a] = lam * shape[a] + 1.0;
        for (int k = 0; k < d; ++k) {
          scale[a * d + k] = lam * scale[a * d + k] + sample[a * d + k] * sample[a * d + k];
          bias[a * d + k] = lam * bias[a * d + k] + bias_in[a * d + k];
        }
      }
      return;
    }
    const bool full = filled == N;
    for (int a = 0; a < n; ++a) {
      if (!full) shape[a] += 1.0;
      for (int k = 0; k < d; ++k) {
        const double sq = sample[a * d + k] * sample[a * d + k];
        const size_t slot = (size_t(head) * n + a) * d + k;
        if (full) {
          scale[a * d + k] -= ring[slot];
          bias[a * d + k] -= ring_bias[slot];
        }
        ring[slot] = sq;
        ring_bias[slot] = bias_in[a * d + k];
        scale[a * d + k] += sq;
        bias[a * d + k] += bias_in[a * d + k];
      }
    }
    if (!full) filled += 1;
    head = (head + 1) % N;
    if (head == 0) {  // re-sum once per lap, so that add/subtract rounding cannot drift
      for (int a = 0; a < n; ++a)
        for (int k = 0; k < d; ++k) {
          double s = prior[a * d + k], b = 0.0;
          for (int j = 0; j < N; ++j) {
            s += ring[(size_t(j) * n + a) * d + k];
            b += ring_bias[(size_t(j) * n + a) * d + k];
          }
          scale[a * d + k] = s;
          bias[a * d + k] = b;
        }
    }
  }

  // the evolving state, for save and restore: f(name, vector) or f(name, int)
  template <class F>
  void state_fields(F&& f) {
    f("shape", shape); f("scale", scale); f("bias", bias); f("ring", ring); f("ring_bias", ring_bias);
    f("head", head); f("filled", filled);
  }

  // eq. (15): Diag(Phi) / (eps + 1 + p), floored (InverseWishart.estimate)
  void estimate(double* out) const {
    for (int a = 0; a < n; ++a) {
      const double den = shape[a] + 1.0 + p;
      for (int k = 0; k < d; ++k) {
        const double num = bias_correction ? scale[a * d + k] - bias[a * d + k] : scale[a * d + k];
        const double v = num / den;
        out[a * d + k] = v > floor_ ? v : floor_;
      }
    }
  }
};

// ====================================================================== the engine
class Engine {
 public:
  // ---- configuration (set once, from the Python side's validated config)
  pinocchio::Model model;
  std::vector<pinocchio::Data> datas;  // one per thread
  std::vector<Scratch> scratch;        // one per thread
  int n, m, L, p, N, threads = 1;
  bool shared_q = false;               // the M^-1 saving for the points that share the mean's q
  bool sqrt_form = false;              // estimator.ukf.form = "square-root": cov holds the lower factor S
  // filter
  double c = 0, w = 0, wc0 = 0;        // sigma spread, non-central weight 1/(2c^2), central cov weight
  int stages = 1, substeps = 1;
  std::vector<std::vector<double>> a_tab;  // RK stage coefficients, row s (s >= 1)
  std::vector<double> b_tab;
  double h = 1e-3;
  double ivv = 1.0;                    // initial velocity variance (measure = position)
  bool estimate_V = false;
  std::vector<double> V0;              // (L,)
  IW iwR, iwV;
  // selection
  int sel_kind = 0, sel_every = 1;     // 0: all neighbours, 1: noise threshold
  std::vector<double> xi;              // (m,)
  // controller
  std::vector<double> alpha, beta, kappa;  // (n,)
  int bae_mode = 1;
  double bae_scale = 1.0, phi = 0.0, ff_gain = 1.0;
  bool fallback_all = true;
  // signals and plant
  bool transmit_q_meas = false, transmit_qd_meas = false, self_meas = false;  // simulation.transmit, self_signal
  int p_stages = 4, p_substeps = 1;
  std::vector<std::vector<double>> pa_tab;
  std::vector<double> pb_tab;
  std::vector<double> b_lead;          // (n,) leader links
  // model mismatch (robot.model_mass_scale): the plants' own model, when it differs from the followers'
  bool own_plant = false;
  pinocchio::Model plant_model;
  std::vector<pinocchio::Data> plant_datas;
  // communication delay (simulation.message_delay): the neighbours use the message of step max(k - d, 0);
  // the last d + 1 messages (q, qd, qdd_hat (n, m) and the noise levels R (n, p)) in slots k mod (d + 1)
  int message_delay = 0;
  // the Jacobi exchange (simulation.exchange): the plants apply the torque of the previous step (zero first)
  bool torque_delay = false;
  std::vector<double> tau_applied;     // (n, m)
  std::vector<double> sent_q, sent_qd, sent_qdd, sent_R;

  int n_net = 0;                       // agents in the network (the inbox rows)
  // the topology's sparsity (index_topology): per phase s and agent i the agents it hears,
  // cols[s][i]; per agent, those it hears in any phase, cols_any[i]; per phase and agent j,
  // the agents that hear it, rows[s][j]
  std::vector<std::vector<std::vector<int>>> cols, rows;
  std::vector<std::vector<int>> cols_any;

  // ---- evolving state
  std::vector<double> q, v, mean, cov, qdd_hat, qdd_var, R, V, omega, tau, y;
  std::vector<double> s_now;           // (n, m) the sliding variable of the last law, eq. (20) (recorded only)
  long k = 0;
  std::vector<Event> events;
  // work arrays of the update and the control law (sized once)
  std::vector<double> innovation, correction, hph, zeros_L;
  std::vector<char> ok;

  Engine(const std::string& model_text, int n_, int m_, int p_, int threads_, int n_net_ = -1)
      : n(n_), m(m_), L(2 * m_), p(p_), N(4 * m_ + 1), threads(std::max(1, threads_)),
        n_net(n_net_ < 0 ? n_ : n_net_) {
    model.loadFromString(model_text);
    init();
  }
  Engine(pinocchio::Model model_, int n_, int p_, int threads_, int n_net_)
      : model(std::move(model_)), n(n_), m(model.nv), L(2 * model.nv), p(p_), N(4 * model.nv + 1),
        threads(std::max(1, threads_)), n_net(n_net_) {
    init();
  }
  void init() {
    if (model.nv != m) throw std::invalid_argument("the model's nv differs from m");
    if (m > 64) throw std::invalid_argument("the compiled core supports at most 64 joints");
    if (p != m && p != L) throw std::invalid_argument("p must be m or 2m");
    for (int i = 0; i < threads; ++i) datas.emplace_back(model);
    scratch.resize(threads);
    q.assign(n * m, 0.0); v.assign(n * m, 0.0); mean.assign(n * L, 0.0); cov.assign(n * L * L, 0.0);
    qdd_hat.assign(n * m, 0.0); qdd_var.assign(n * m, 0.0); R.assign(n * p, 0.0); V.assign(n * L, 0.0);
    omega.assign(size_t(n) * n_net * m, 1.0); tau.assign(n * m, 0.0); y.assign(n * p, 0.0);
    innovation.assign(n * p, 0.0); correction.assign(n * L, 0.0); hph.assign(n * p, 0.0);
    zeros_L.assign(n * L, 0.0); ok.assign(n, 1); s_now.assign(n * m, 0.0);
  }

  // the plants' model, when it is not the followers' (model mismatch)
  void set_plant_model(const std::string& model_text) {
    plant_model.loadFromString(model_text);
    if (plant_model.nv != m) throw std::invalid_argument("the plant model's nv differs from m");
    plant_datas.clear();
    for (int i = 0; i < threads; ++i) plant_datas.emplace_back(plant_model);
    own_plant = true;
  }

  // the evolving state of the local agents, for save and restore: f(name, vector | long | int)
  // (the plants' q, v are included: a simulation restores them, an FMU leaves them unused)
  template <class F>
  void state_fields(F&& f) {
    omega_dirty = true;  // a restore may change Omega: the next Assumption 2 check runs in full
    f("q", q); f("v", v); f("mean", mean); f("cov", cov); f("qdd_hat", qdd_hat); f("qdd_var", qdd_var);
    f("R", R); f("V", V); f("omega", omega); f("tau", tau); f("y", y); f("k", k);
    iwR.state_fields([&](const char* nm, auto& x) { f((std::string("iwR.") + nm).c_str(), x); });
    iwV.state_fields([&](const char* nm, auto& x) { f((std::string("iwV.") + nm).c_str(), x); });
  }

  static int tid() {
#ifdef _OPENMP
    return omp_get_thread_num();
#else
    return 0;
#endif
  }
  pinocchio::Data& data() { return datas[tid()]; }
  Scratch& work() {
    Scratch& w = scratch[tid()];
    if (int(w.km.size()) != stages || int(w.KQ.size()) != p_stages || int(w.S.size()) != L * L)
      w.resize(m, L, N, stages, p_stages);
    return w;
  }

  // f(std::integral_constant<int, M>) with M = m for the joint counts given compile-time kernels (the
  // Omni's 3, the common 6), else M = 0 (sizes at run time): the same code, unrolled where it is fixed
  template <class F>
  decltype(auto) sized(F&& f) const {
    switch (m) {
      case 3: return f(std::integral_constant<int, 3>{});
      case 6: return f(std::integral_constant<int, 6>{});
      default: return f(std::integral_constant<int, 0>{});
    }
  }

  // f(a) for every local agent, spread over the core's threads when there are several (no OpenMP
  // region at all on one thread: even an inactive region costs the runtime an allocation)
  template <class F>
  void for_agents(F&& f) {
#ifdef _OPENMP
    if (threads > 1) {
#pragma omp parallel for num_threads(threads) schedule(static)
      for (int a = 0; a < n; ++a) f(a);
      return;
    }
#endif
    for (int a = 0; a < n; ++a) f(a);
  }

  // ------------------------------------------------------------ ukf: sigma points (kernels.sigma_inputs)
  // Factor cov[a] (LLT); on failure repair it as safe_cholesky does and record the event.
  // Returns false if the covariance is not finite (a divergence).
  template <int M_ = 0>
  bool factor(int a, double* P, double* S, double t) {
    const int L = 2 * fixed_or<M_>(m);
    Eigen::Map<Mat> Pm(P, L, L);
    if (!all_finite(P, L * L)) return false;
    if (cholesky<2 * M_>(P, S, L)) return true;
    // eigenvalue flooring (ukf.safe_cholesky)
    Mat Pa = 0.5 * (Pm + Pm.transpose());
    Eigen::SelfAdjointEigenSolver<Mat> es(Pa);
    Vec wv = es.eigenvalues();
    const double wmax = wv.cwiseAbs().maxCoeff();
    const double fl = std::max(1e-12 * std::max(wmax, 1e-300), 1e-300);
    Mat U = es.eigenvectors();
    Mat fixed = U * wv.cwiseMax(fl).asDiagonal() * U.transpose();
    fixed = (0.5 * (fixed + fixed.transpose())).eval();
    Pm = fixed;
#pragma omp critical
    events.push_back({0, a, t, wv[0]});
    if (!cholesky(P, S, L)) {  // the floor makes this unreachable, as in ukf.safe_cholesky
      for (int i = 0; i < L; ++i) P[i * L + i] += fl;
      cholesky(P, S, L);
    }
    return true;
  }

  // ------------------------------------------------------------ ukf: eqs. (8)-(9) at one stage
  // (CDUKF._derivatives: sigma_inputs + ABA of every sigma point + accel_moments), one agent.
  template <int M_ = 0>
  bool derivatives(int a, const double* ma, double* Pa, const double* tau_a, const double* Va, double* dm,
                   double* dP, double* am, double* av, double t) {
    const int m = fixed_or<M_>(this->m), L = 2 * m, N = 2 * L + 1;
    Scratch& sc = work();
    std::vector<double>& A = sc.A;
    std::vector<double>& cross = sc.cross;
    // the covariance form factors P; the square-root form carries the factor, and its rate here is the
    // acceleration's part alone, which does not read P (CDUKF._sqrt_derivatives with full = False)
    const double* S = sc.S.data();
    const double* P = Pa;
    if (sqrt_form) {
      if (!all_finite(Pa, L * L)) return false;
      S = Pa;
    } else if (!factor<M_>(a, Pa, sc.S.data(), t)) {
      return false;
    }
    pinocchio::Data& d = data();
    Vec& qs = sc.qs;
    Vec& vs = sc.vs;
    Vec& ts = sc.ts;
    for (int kk = 0; kk < m; ++kk) ts[kk] = tau_a[kk];
    // The sigma points along the velocity columns of the lower-triangular factor (j >= m), and the
    // central point, share the mean's q: their accelerations use one M^-1(q) and one RNEA each,
    // a = M^-1 (tau - (C v + g)), which is exactly what ABA computes (an exact saving).
    if (shared_q) {
      for (int kk = 0; kk < m; ++kk) qs[kk] = ma[kk];
      pinocchio::computeMinverse(model, d, qs);
      // the upper triangle as computed, mirrored into the lower one (RobotModel.inverse_mass_matrix)
      for (int r = 0; r < m; ++r)
        for (int cc = 0; cc < m; ++cc) sc.Minv(r, cc) = cc >= r ? d.Minv(r, cc) : d.Minv(cc, r);
    }
    for (int i = 0; i < N; ++i) {
      const int j = i == 0 ? -1 : (i <= L ? i - 1 : i - 1 - L);
      const double sign = i <= L ? 1.0 : -1.0;
      const bool same_q = shared_q && (j < 0 || j >= m);
      for (int kk = 0; kk < m; ++kk) {
        qs[kk] = j < 0 ? ma[kk] : ma[kk] + sign * (c * S[kk * L + j]);
        vs[kk] = j < 0 ? ma[m + kk] : ma[m + kk] + sign * (c * S[(m + kk) * L + j]);
      }
      if (same_q) {
        pinocchio::rnea(model, d, qs, vs, sc.zero);
        // M^-1 (tau - nle), each row summed in index order as kernels.minv_accelerations; sc.Minv is
        // exactly symmetric (mirrored above), so the innermost loop reads its row jj contiguously
        double* ai = &A[i * m];
        const double* minv = sc.Minv.data();
        for (int kk = 0; kk < m; ++kk) ai[kk] = 0.0;
        for (int jj = 0; jj < m; ++jj) {
          const double rj = ts[jj] - d.tau[jj];
          const double* row = minv + jj * m;
          for (int kk = 0; kk < m; ++kk) ai[kk] += row[kk] * rj;
        }
      } else {
        pinocchio::aba(model, d, qs, vs, ts, pinocchio::Convention::WORLD);  // as abaInParallel
        for (int kk = 0; kk < m; ++kk) A[i * m + kk] = d.ddq[kk];
      }
    }
    const double inv2c = 0.5 / c;
    for (int kk = 0; kk < m; ++kk) {
      const double a0 = A[kk];
      double s = 0.0;
      for (int j = 0; j < L; ++j) s += (A[(1 + j) * m + kk] - a0) + (A[(1 + L + j) * m + kk] - a0);
      const double abar = a0 + w * s;
      am[kk] = abar;
      const double d0 = a0 - abar;
      double var = wc0 * d0 * d0;
      for (int j = 0; j < L; ++j) {
        const double dp = A[(1 + j) * m + kk] - abar, dn = A[(1 + L + j) * m + kk] - abar;
        var += w * (dp * dp + dn * dn);
      }
      av[kk] = var > 0.0 ? var : 0.0;
      dm[kk] = sqrt_form ? 0.0 : ma[m + kk];  // the square-root form's linear_flow takes dq/dt = qd
      dm[m + kk] = abar;
    }
    // the differences of opposite sigma points, once; then each sum in j order as kernels.accel_moments
    std::vector<double>& D = sc.D;
    for (int j = 0; j < L; ++j)
      for (int kk = 0; kk < m; ++kk) D[j * m + kk] = A[(1 + j) * m + kk] - A[(1 + L + j) * m + kk];
    double* acc = sc.rowsum.data();
    for (int l = 0; l < L; ++l) {
      for (int kk = 0; kk < m; ++kk) {
        cross[l * L + kk] = sqrt_form ? 0.0 : P[l * L + m + kk];
        acc[kk] = 0.0;
      }
      for (int j = 0; j <= l; ++j) {  // S is lower triangular: the terms j > l are exact zeros
        const double slj = S[l * L + j];
        const double* dj = &D[j * m];
        for (int kk = 0; kk < m; ++kk) acc[kk] += slj * dj[kk];
      }
      for (int kk = 0; kk < m; ++kk) cross[l * L + m + kk] = inv2c * acc[kk];
    }
    double* out = sqrt_form ? sc.dPs.data() : dP;
    for (int i = 0; i < L; ++i) {
      for (int j = 0; j < L; ++j) out[i * L + j] = cross[i * L + j] + cross[j * L + i];
      out[i * L + i] += Va[i];
    }
    if (sqrt_form) sqrt_rate(S, out, dP, L, sc.Ys.data(), sc.Ms.data());
    return true;
  }

  // ------------------------------------------------------------ rk: y + dt sum_s c_s k_s (integrators.combine)
  // Per element, the operations of integrators.combine in its order: acc = k_s0 c_s0, then acc + k_s c_s
  // over the nonzero coefficients, then y + dt acc.  The stages are the outer loop, the elements the inner
  // one (contiguous, vectorizable), with out as the accumulator (out never aliases y or a stage here).
  template <int SIZE = 0>
  static void combine(const double* y, int size_, double dt, const std::vector<double>& coeffs,
                      const std::vector<std::vector<double>>& ks, double* out) {
    const int size = fixed_or<SIZE>(size_);
    bool any = false;
    for (size_t s = 0; s < coeffs.size(); ++s) {
      const double cf = coeffs[s];
      if (cf == 0.0) continue;
      const double* k = ks[s].data();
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

  // ------------------------------------------------------------ ukf: predict one agent over h (CDUKF.predict)
  bool predict_agent(int a, double t) {
    return sized([&](auto M) { return predict_agent_<decltype(M)::value>(a, t); });
  }
  template <int M_>
  bool predict_agent_(int a, double t) {
    const int m = fixed_or<M_>(this->m), L = 2 * m;
    double* ma = &mean[a * L];
    double* Pa = &cov[a * L * L];
    const double dt = h / substeps;
    Scratch& sc = work();
    std::vector<double>& acc_hat = sc.acc_hat;
    std::vector<double>& acc_var = sc.acc_var;
    std::fill(acc_hat.begin(), acc_hat.end(), 0.0);
    std::fill(acc_var.begin(), acc_var.end(), 0.0);
    // the square-root form: Strang splitting, the linear part (dq/dt = qd and the process noise) taken
    // exactly for half an interval before and after the acceleration's sigma-point rate (CDUKF.predict)
    const double* Vrate = sqrt_form ? &zeros_L[a * L] : &V[a * L];
    const double half = 0.5 * dt;
    for (int sub = 0; sub < substeps; ++sub) {
      const double t0 = t + sub * dt;
      if (sqrt_form) linear_flow(ma, Pa, &V[a * L], half, L, sc.Gt.data(), sc.hv.data());
      for (int s = 0; s < stages; ++s) {
        if (s == 0) {
          std::copy(ma, ma + L, sc.ms.begin());
          std::copy(Pa, Pa + L * L, sc.Ps.begin());
        } else {
          combine<2 * M_>(ma, L, dt, a_tab[s], sc.km, sc.ms.data());
          combine<4 * M_ * M_>(Pa, L * L, dt, a_tab[s], sc.kP, sc.Ps.data());
        }
        // a repair changes only this stage's copy (as CDUKF._derivatives rebinds its local cov)
        if (!derivatives<M_>(a, sc.ms.data(), sc.Ps.data(), &tau[a * m], Vrate, sc.km[s].data(), sc.kP[s].data(),
                         sc.am.data(), sc.av.data(), t0))
          return false;
        const double wgt = b_tab[s] / substeps;
        for (int kk = 0; kk < m; ++kk) {
          acc_hat[kk] += wgt * sc.am[kk];
          acc_var[kk] += wgt * sc.av[kk];
        }
      }
      combine<2 * M_>(ma, L, dt, b_tab, sc.km, sc.newm.data());
      combine<4 * M_ * M_>(Pa, L * L, dt, b_tab, sc.kP, sc.newP.data());
      std::copy(sc.newm.begin(), sc.newm.end(), ma);
      std::copy(sc.newP.begin(), sc.newP.end(), Pa);
      if (sqrt_form) linear_flow(ma, Pa, &V[a * L], half, L, sc.Gt.data(), sc.hv.data());
    }
    for (int kk = 0; kk < m; ++kk) {
      qdd_hat[a * m + kk] = acc_hat[kk];
      qdd_var[a * m + kk] = acc_var[kk];
    }
    return true;
  }

  // ------------------------------------------------------------ ukf: the linear update (kernels.linear_update)
  // returns -1, or the agent whose innovation covariance is singular
  // one agent's update; false when its innovation covariance is not positive definite
  bool update_agent(int a, const double* yk, std::vector<double>& innovation, std::vector<double>& correction,
                    std::vector<double>& hph) {
    if (sqrt_form) return sqrt_update_agent(a, yk, innovation, correction, hph);
    return sized([&](auto M) {
      constexpr int M_ = decltype(M)::value;
      return p == L ? update_agent_<M_, 2 * M_>(a, yk, innovation, correction, hph)
                    : update_agent_<M_, M_>(a, yk, innovation, correction, hph);
    });
  }
  template <int M_, int P_>
  bool update_agent_(int a, const double* yk, std::vector<double>& innovation, std::vector<double>& correction,
                     std::vector<double>& hph) {
    const int L = 2 * fixed_or<M_>(m), p = fixed_or<P_>(this->p);
    Scratch& sc = work();
    double* Pa = &cov[a * L * L];
    double* ma = &mean[a * L];
    double* Py = sc.Py.data();
    double* PxyT = sc.PxyT.data();
    double* Kt = sc.Kt.data();
    for (int i = 0; i < p; ++i)
      for (int j = 0; j < p; ++j) Py[i * p + j] = Pa[i * L + j];
    for (int i = 0; i < p; ++i) {
      Py[i * p + i] += R[a * p + i];
      hph[a * p + i] = Pa[i * L + i];
    }
    for (int i = 0; i < p; ++i)  // Pxy = P[:, :p], so Pxy^T[i, l] = P[l, i]
      for (int l = 0; l < L; ++l) PxyT[i * L + l] = Pa[l * L + i];
    if (!spd_solve<P_, 2 * M_>(Py, PxyT, sc.G.data(), Kt, p, L)) return false;  // Py K^T = Pxy^T
    for (int i = 0; i < p; ++i) innovation[a * p + i] = yk[a * p + i] - ma[i];
    for (int l = 0; l < L; ++l) {
      double s = 0.0;
      for (int i = 0; i < p; ++i) s += Kt[i * L + l] * innovation[a * p + i];
      correction[a * L + l] = s;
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

  // the square-root form's update (kernels.sqrt_update): the pre-array [[sqrt R, H S], [0, S]]
  // triangularised to [[S_y, 0], [Kbar, S+]]; X+ = X- + Kbar S_y^-1 nu.  False when S_y is singular.
  bool sqrt_update_agent(int a, const double* yk, std::vector<double>& innovation, std::vector<double>& correction,
                         std::vector<double>& hph) {
    Scratch& sc = work();
    double* Sa = &cov[a * L * L];
    double* ma = &mean[a * L];
    const int r = p + L;
    double* G = sc.Gt.data();
    double* z = sc.rowsum.data();
    std::fill(G, G + r * r, 0.0);
    for (int i = 0; i < p; ++i) {
      G[i * r + i] = std::sqrt(R[a * p + i]);
      double s = 0.0;
      for (int j = 0; j < L; ++j) {
        G[i * r + p + j] = Sa[i * L + j];
        s += Sa[i * L + j] * Sa[i * L + j];
      }
      hph[a * p + i] = s;
    }
    for (int i = 0; i < L; ++i)
      for (int j = 0; j <= i; ++j) G[(p + i) * r + p + j] = Sa[i * L + j];
    tria(G, r, r, sc.hv.data());
    for (int i = 0; i < p; ++i)
      if (!(G[i * r + i] > 0.0)) return false;
    for (int i = 0; i < p; ++i) innovation[a * p + i] = yk[a * p + i] - ma[i];
    for (int i = 0; i < p; ++i) {  // S_y z = nu
      double s = innovation[a * p + i];
      for (int kk = 0; kk < i; ++kk) s -= G[i * r + kk] * z[kk];
      z[i] = s / G[i * r + i];
    }
    for (int l = 0; l < L; ++l) {
      double s = 0.0;
      for (int kk = 0; kk < p; ++kk) s += G[(p + l) * r + kk] * z[kk];
      correction[a * L + l] = s;
      ma[l] = ma[l] + s;
      for (int j = 0; j < L; ++j) Sa[l * L + j] = j <= l ? G[(p + l) * r + p + j] : 0.0;
    }
    return true;
  }

  // the discrete update of every agent (kernels.linear_update); -1, or the first agent whose
  // innovation covariance is singular
  int update(const double* yk, std::vector<double>& innovation, std::vector<double>& correction,
             std::vector<double>& hph, std::vector<char>& ok) {
    for_agents([&](int a) { ok[a] = update_agent(a, yk, innovation, correction, hph) ? 1 : 0; });
    for (int a = 0; a < n; ++a)
      if (!ok[a]) return a;
    return -1;
  }

  // ------------------------------------------------------------ one plant over [t, t + h], tau held (Plant.step)
  void plant_agent(int a) {
    sized([&](auto M) { plant_agent_<decltype(M)::value>(a); });
  }
  template <int M_>
  void plant_agent_(int a) {
    const int m = fixed_or<M_>(this->m);
    const double pdt = h / p_substeps;
      const pinocchio::Model& pm = own_plant ? plant_model : model;
      pinocchio::Data& d = own_plant ? plant_datas[tid()] : data();
      Scratch& sc = work();
      double yq[64], yv[64], nq[64], nv[64];
      std::vector<std::vector<double>>& KQ = sc.KQ;
      std::vector<std::vector<double>>& KV = sc.KV;
      for (int kk = 0; kk < m; ++kk) { yq[kk] = q[a * m + kk]; yv[kk] = v[a * m + kk]; }
      Vec& qs = sc.qs;
      Vec& vs = sc.vs;
      Vec& ta = sc.ts;
      const double* ua = torque_delay ? &tau_applied[a * m] : &tau[a * m];
      for (int kk = 0; kk < m; ++kk) ta[kk] = ua[kk];
      for (int sub = 0; sub < p_substeps; ++sub) {
        for (int s = 0; s < p_stages; ++s) {
          if (s == 0) {
            for (int kk = 0; kk < m; ++kk) { qs[kk] = yq[kk]; vs[kk] = yv[kk]; }
          } else {
            combine<M_>(yq, m, pdt, pa_tab[s], KQ, qs.data());
            combine<M_>(yv, m, pdt, pa_tab[s], KV, vs.data());
          }
          for (int kk = 0; kk < m; ++kk) KQ[s][kk] = vs[kk];
          pinocchio::aba(pm, d, qs, vs, ta, pinocchio::Convention::WORLD);  // as abaInParallel
          for (int kk = 0; kk < m; ++kk) KV[s][kk] = d.ddq[kk];
        }
        combine<M_>(yq, m, pdt, pb_tab, KQ, nq);
        combine<M_>(yv, m, pdt, pb_tab, KV, nv);
        for (int kk = 0; kk < m; ++kk) { yq[kk] = nq[kk]; yv[kk] = nv[kk]; }
      }
      for (int kk = 0; kk < m; ++kk) {
        q[a * m + kk] = yq[kk];
        v[a * m + kk] = yv[kk];
      }
    
  }


  // ------------------------------------------------------------ the start: EstimatorState at y0 (FollowerEstimator.init)
  // y0 (n, p) is the first measurement; the filters start at it, with P0 = diag(R0, ivv)
  void start_filters(const double* y0) {
    std::copy(y0, y0 + n * p, y.begin());
    iwR.estimate(R.data());
    std::fill(mean.begin(), mean.end(), 0.0);
    std::fill(cov.begin(), cov.end(), 0.0);
    for (int a = 0; a < n; ++a) {
      for (int i = 0; i < p; ++i) mean[a * L + i] = y[a * p + i];
      for (int i = 0; i < L; ++i) {
        const double var = i < p ? R[a * p + i] : ivv;  // P0, or its factor (CDUKF.initial)
        cov[(a * L + i) * L + i] = sqrt_form ? std::sqrt(var) : var;
      }
    }
    if (estimate_V) {
      iwV.estimate(V.data());
      for (double& x : V) x = x / h;
    } else {
      for (int a = 0; a < n; ++a) std::copy(V0.begin(), V0.end(), V.begin() + a * L);
    }
    std::fill(omega.begin(), omega.end(), 1.0);
    omega_dirty = true;
    std::fill(tau.begin(), tau.end(), 0.0);
    std::fill(qdd_hat.begin(), qdd_hat.end(), 0.0);
    std::fill(qdd_var.begin(), qdd_var.end(), 0.0);
    k = 0;
    events.clear();
  }

  // the plants start at rest at q0 (n, m), the filters at y0 (n, p)
  void start(const double* q0, const double* y0) {
    std::copy(q0, q0 + n * m, q.begin());
    tau_applied.assign(size_t(n) * m, 0.0);
    std::fill(v.begin(), v.end(), 0.0);
    start_filters(y0);
  }

  // ------------------------------------------------------------ step 1: the update with y (FollowerEstimator.update)
  // y holds the measurement y_k (k > 0).  Returns 0, or the event kind of a failure (in events.back()).
  int observe(double t) {
    for (int a = 0; a < n; ++a) {
      if (!all_finite(&cov[a * L * L], L * L)) { events.push_back({3, a, t, 0.0}); return 3; }
    }
    const int bad = update(y.data(), innovation, correction, hph, ok);
    if (bad >= 0) { events.push_back({2, bad, t, 0.0}); return 2; }
    iwR.step(innovation.data(), hph.data());           // eq. (14)
    iwR.estimate(R.data());
    if (estimate_V) {                                   // eq. (13)
      iwV.step(correction.data(), zeros_L.data());
      iwV.estimate(V.data());
      for (double& x : V) x = x / h;
    }
    return 0;
  }

  // ------------------------------------------------------------ the filters alone (noisesel bench: forms)
  // steps filter steps with the torque held: every agent predicts over h, then updates with the next
  // measurement ys (steps, n, p) and its noise estimates.  Returns 0, or the event kind of a failure.
  int filter_steps(const double* ys, long steps) {
    for (long s = 0; s < steps; ++s) {
      const double t = double(k + 1) * h;
      for (int a = 0; a < n; ++a)
        if (!predict_agent(a, double(k) * h)) { events.push_back({1, a, t, 0.0}); return 1; }
      std::copy(ys + size_t(s) * n * p, ys + size_t(s + 1) * n * p, y.begin());
      if (const int st = observe(t)) return st;
      ++k;
    }
    return 0;
  }

  // ------------------------------------------------------------ step 3a: selection, eqs. (16)-(17)
  // The weights local agent i gives the agents cols[0 .. ncols) (those it listens to in some phase
  // of the topology) from their noise levels nl[j * stride + kk].  The others' weights are never
  // used: their links are zero in every phase.
  void reselect(int i, const double* nl, int stride, const int* cols, int ncols) {
    for (int c = 0; c < ncols; ++c)
      for (int kk = 0, j = cols[c]; kk < m; ++kk) {
        double om = 1.0;
        if (sel_kind == 1) {
          const double x = nl[j * stride + kk];
          om = (1.0 - x) * (sgn(xi[kk] - x) + 1.0) / 2.0;
        }
        double& held = omega[(size_t(i) * n_net + j) * m + kk];
        if (!(held == om)) omega_dirty = true;
        held = om;  // stored even when equal, so that its bits (the sign of a zero) are the reference's
      }
  }

  // ------------------------------------------------------------ Assumption 2 on the selected graph (graph.CutLog)
  // Whenever the held weights or the topology phase change: per joint, the followers that no path from
  // the leader reaches (j -> i when A_ij Omega_ij > 0, leader -> i when b_i > 0).  A change of that set
  // is logged as (step, joint, the followers cut off (1-based), empty when all are reached again).
  struct Cut { long k; int joint; std::vector<int> agents; };
  std::vector<Cut> cuts;
  bool omega_dirty = true;        // Omega changed since the last check (or may have: a start, a restore)
  std::vector<char> reached;      // (n) the search's scratch
  std::vector<int> queue;         // (n)
  int phase_checked = -1;
  std::vector<char> cut_state;  // (m, n): 1 where cut off at the last check

  void check_cuts(long k_now, int ph, const double* A) {
    if (ph == phase_checked && !omega_dirty) return;
    phase_checked = ph;
    omega_dirty = false;
    if (cut_state.empty()) cut_state.assign(size_t(m) * n, 0);
    reached.resize(n);
    queue.resize(n);
    for (int kk = 0; kk < m; ++kk) {
      std::fill(reached.begin(), reached.end(), 0);
      int head = 0, tail = 0;
      for (int i = 0; i < n; ++i)
        if (b_lead[i] > 0.0) { reached[i] = 1; queue[tail++] = i; }
      while (head < tail) {
        const int j = queue[head++];
        for (int i : rows[ph][j])
          if (!reached[i] && A[size_t(i) * n + j] * omega[(size_t(i) * n_net + j) * m + kk] > 0.0) {
            reached[i] = 1;
            queue[tail++] = i;
          }
      }
      bool changed = false;
      for (int i = 0; i < n; ++i) {
        const char c = reached[i] ? 0 : 1;
        changed = changed || c != cut_state[size_t(kk) * n + i];
        cut_state[size_t(kk) * n + i] = c;
      }
      if (changed) {
        Cut c{k_now, kk + 1, {}};
        for (int i = 0; i < n; ++i)
          if (cut_state[size_t(kk) * n + i]) c.agents.push_back(i + 1);
        cuts.push_back(std::move(c));
      }
    }
  }

  // ------------------------------------------------------------ step 3b: the law, eqs. (18)-(21) (kernels.ntsm_law)
  // Local agent i's commanded acceleration D^-1 u from the inbox of every agent's message
  // (msg_q, msg_qd, nb_qdd (n_net, m)), its adjacency row Arow (n_net), its own signals sq, sqd,
  // its leader link b and the leader's q0, qd0, qdd0 (lead, 3m).  The sums run over the nonzero
  // entries cols[0 .. ncols) of Arow only, in index order: a zero link adds exactly zero, so this
  // is the dense sum of kernels.ntsm_law, without the O(n) scan per agent.
  void law(int i, const double* Arow, const int* cols, int ncols, const double* msg_q, const double* msg_qd,
           const double* nb_qdd, const double* sq, const double* sqd, double b, const double* lead,
           double* acc_i) {  // writes acc_i and the recorded s_now[i]
    const double *q0 = lead, *qd0 = lead + m, *qdd0 = lead + 2 * m;
    double Dk[64], ek[64], edk[64], ffk[64], nbk[64];
    bool dead[64];
    const double* om = &omega[size_t(i) * n_net * m];
    for (int kk = 0; kk < m; ++kk) {
      double dsum = 0.0, e = 0.0, ed = 0.0, ff = 0.0;
      for (int c = 0; c < ncols; ++c) {
        const int j = cols[c];
        const double wij = Arow[j] * om[j * m + kk];
        dsum += wij;
        e -= wij * msg_q[j * m + kk];
        ed -= wij * msg_qd[j * m + kk];
        ff += wij * nb_qdd[j * m + kk];
      }
      if (dsum <= 0.0 && b <= 0.0 && fallback_all) {
        for (int c = 0; c < ncols; ++c) {
          const int j = cols[c];
          const double wij = Arow[j];
          dsum += wij;
          e -= wij * msg_q[j * m + kk];
          ed -= wij * msg_qd[j * m + kk];
          ff += wij * nb_qdd[j * m + kk];
        }
      }
      const double nb_ = dsum;
      dsum += b;
      ek[kk] = dsum * sq[kk] + e - b * q0[kk];
      edk[kk] = dsum * sqd[kk] + ed - b * qd0[kk];
      ffk[kk] = ff_gain * ff + b * qdd0[kk];
      Dk[kk] = dsum;
      dead[kk] = dsum <= 0.0;
      nbk[kk] = nb_;
    }
    double bae = 0.0;
    for (int kk = 0; kk < m; ++kk) {
      if (!dead[kk]) {
        if (bae_mode == 1) bae += nbk[kk] * std::sqrt(qdd_var[i * m + kk]);
        else if (bae_mode == 2) bae += nbk[kk] * qdd_var[i * m + kk];
      }
    }
    const double bae_i = bae_scale * bae;
    for (int kk = 0; kk < m; ++kk) {
      const double s = ek[kk] + beta[i] * spow(edk[kk], alpha[i]);       // eq. (20)
      s_now[i * m + kk] = s;
      const double sw = phi > 0.0 ? std::min(1.0, std::max(-1.0, s / phi)) : sgn(s);
      const double u = -spow(edk[kk], 2.0 - alpha[i]) / (alpha[i] * beta[i]) + ffk[kk] - (bae_i + kappa[i]) * sw;
      acc_i[kk] = dead[kk] ? 0.0 : u / Dk[kk];
    }
  }

  // the index of the nonzero links of adj (S, n, n)
  void index_topology(const double* adj, int S) {
    cols.assign(S, std::vector<std::vector<int>>(n));
    rows.assign(S, std::vector<std::vector<int>>(n));
    cols_any.assign(n, {});
    for (int s = 0; s < S; ++s)
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
          if (adj[(size_t(s) * n + i) * n + j] != 0.0) {
            cols[s][i].push_back(j);
            rows[s][j].push_back(i);
          }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j)
        for (int s = 0; s < S; ++s)
          if (adj[(size_t(s) * n + i) * n + j] != 0.0) {
            cols_any[i].push_back(j);
            break;
          }
  }

  // ------------------------------------------------------------ step 3c: tau = RNEA(q, qd, D^-1 u) (NTSM.torque)
  void torque(int a, const double* sq, const double* sqd, const double* acc_a) {
    pinocchio::Data& d = data();
    Eigen::Map<const Vec> qa(sq, m), va(sqd, m), aa(acc_a, m);
    pinocchio::rnea(model, d, qa, va, aa);
    for (int kk = 0; kk < m; ++kk) tau[a * m + kk] = d.tau[kk];
  }

  // ------------------------------------------------------------ one chunk of steps (Scenario._run)
  // Inputs, for the global steps k .. k1 (inclusive; the last step records but does not advance when last):
  //   zs (K+1, n, p) scaled measurement noise; w (K, n, 2m) process-noise increments or null;
  //   lead (K+1, 3, m) q0, qd0, qdd0; gphase (K+1,) topology phase; adj (S, n, n); t_all (K+1,)
  // Outputs (recorded every dec steps, at row r = k / dec): rq, rqd, rqh, rqdh, rtau, rnl, rsel, rs (T, n, m)
  // Returns (status, steps done); status 0 ok, else an event kind (see Event) in events.back().
  struct Record { double *q, *qd, *q_hat, *qd_hat, *tau, *noise_level, *selection, *s; };
  std::pair<int, long> run(long k1, bool last, int dec, const double* Z, const double* w, const double* lead,
                           const int64_t* gphase, const double* adj, int n_phases, const double* t_all,
                           const Record& rec) {
    index_topology(adj, n_phases);
    std::vector<double> msg_q(n * m), msg_qd(n * m), msg_qdd(n * m), self_q(n * m), self_qd(n * m), acc(n * m);
    std::vector<double> posterior(n * L);
    const long start_k = k;
    for (; k <= k1; ++k) {
      const double t = t_all[k];
      // 1: the filter update with y_k, then the noise estimates (FollowerEstimator.update)
      if (k > 0) {
        const int status = observe(t);
        if (status) return {status, k - start_k};
      }
      std::copy(mean.begin(), mean.end(), posterior.begin());  // what LocalGroup.estimate() reports
      // 2: the message (FollowerController.message)
      for (int a = 0; a < n; ++a)
        for (int kk = 0; kk < m; ++kk) {
          msg_q[a * m + kk] = transmit_q_meas ? y[a * p + kk] : mean[a * L + kk];
          msg_qd[a * m + kk] = transmit_qd_meas ? y[a * p + m + kk] : mean[a * L + m + kk];
          self_q[a * m + kk] = self_meas ? y[a * p + kk] : mean[a * L + kk];
          self_qd[a * m + kk] = self_meas ? y[a * p + m + kk] : mean[a * L + m + kk];
        }
      // the messages the neighbours act on: these, or those of step max(k - d, 0) (Scenario._run's `sent`)
      // (q̈̂ is copied: the parallel loop below overwrites qdd_hat while other agents' laws read it)
      std::copy(qdd_hat.begin(), qdd_hat.end(), msg_qdd.begin());
      const double *heard_q = msg_q.data(), *heard_qd = msg_qd.data(), *heard_qdd = msg_qdd.data(),
                   *heard_R = R.data();
      if (message_delay > 0) {
        const int slots = message_delay + 1;
        if (int(sent_q.size()) != slots * n * m) {
          sent_q.assign(size_t(slots) * n * m, 0.0); sent_qd = sent_q; sent_qdd = sent_q;
          sent_R.assign(size_t(slots) * n * p, 0.0);
        }
        const size_t put = size_t(k % slots), get = size_t((k >= message_delay ? k - message_delay : 0) % slots);
        std::copy(msg_q.begin(), msg_q.end(), sent_q.begin() + put * n * m);
        std::copy(msg_qd.begin(), msg_qd.end(), sent_qd.begin() + put * n * m);
        std::copy(qdd_hat.begin(), qdd_hat.end(), sent_qdd.begin() + put * n * m);
        std::copy(R.begin(), R.end(), sent_R.begin() + put * n * p);
        heard_q = &sent_q[get * n * m]; heard_qd = &sent_qd[get * n * m]; heard_qdd = &sent_qdd[get * n * m];
        heard_R = &sent_R[get * n * p];
      }
      // 3: selection (held for sel_every steps), control law, torque (FollowerController.act)
      const int ph = int(gphase[k]);
      const double* A = adj + size_t(ph) * n * n;
      if (k % sel_every == 0)
        for (int i = 0; i < n; ++i) reselect(i, heard_R, p, cols_any[i].data(), int(cols_any[i].size()));
      if (k % sel_every == 0 || k == 0 || gphase[k] != gphase[k - 1]) check_cuts(k, ph, A);
      const double* ld = lead + size_t(k) * 3 * m;
      // Per agent, in one parallel region: the control law, tau = RNEA(q, qd, D^-1 u) (NTSM.torque),
      // the filter prediction to t + h (eqs. 8-9) and the plant over [t, t + h].  Each agent's law reads
      // only this step's messages (copies made above) and its own row of Omega; q, qd are recorded
      // before the plants move.
      const bool record = k % dec == 0;
      const bool final_step = k == k1 && last;
      const size_t off = size_t(k / dec) * n * m;
      if (record)
        for (int i = 0; i < n * m; ++i) {
          rec.q[off + i] = q[i];
          rec.qd[off + i] = v[i];
        }
      int fail = -1;
      std::fill(ok.begin(), ok.end(), 1);
      for_agents([&](int a) {
        law(a, A + size_t(a) * n, cols[ph][a].data(), int(cols[ph][a].size()), heard_q, heard_qd,
            heard_qdd, &self_q[a * m], &self_qd[a * m], b_lead[a], ld, &acc[a * m]);
        torque(a, &self_q[a * m], &self_qd[a * m], &acc[a * m]);
        ok[a] = predict_agent(a, t) ? 1 : 0;
        if (!final_step) plant_agent(a);
        if (torque_delay) std::copy(&tau[a * m], &tau[a * m] + m, &tau_applied[a * m]);
      });
      for (int a = 0; a < n; ++a)
        if (!ok[a]) { fail = a; break; }
      if (record) {
        for (int a = 0; a < n; ++a)
          for (int kk = 0; kk < m; ++kk) {
            rec.tau[off + a * m + kk] = tau[a * m + kk];
            rec.noise_level[off + a * m + kk] = R[a * p + kk];
            rec.q_hat[off + a * m + kk] = posterior[a * L + kk];
            rec.qd_hat[off + a * m + kk] = posterior[a * L + m + kk];
            rec.s[off + a * m + kk] = s_now[a * m + kk];
          }
        // diag Omega_j as received: sum_i A_ij Omega_ij / sum_i A_ij (1 where nobody listens)
        for (int j = 0; j < n; ++j) {
          const std::vector<int>& hear = rows[ph][j];  // the nonzero A_ij, in index order
          double deg = 0.0;
          for (int i : hear) deg += A[i * n + j];
          for (int kk = 0; kk < m; ++kk) {
            double s = 0.0;
            for (int i : hear) s += A[i * n + j] * omega[(i * n + j) * m + kk];
            rec.selection[off + j * m + kk] = deg > 0 ? s / std::max(deg, 1e-300) : 1.0;
          }
        }
      }
      if (fail >= 0) {
        events.push_back({1, fail, t, 0.0});
        return {1, k - start_k};
      }
      if (final_step) { ++k; break; }
      if (w != nullptr) {
        const double* wk = w + size_t(k) * n * L;
        for (int a = 0; a < n; ++a)
          for (int kk = 0; kk < m; ++kk) {
            q[a * m + kk] = q[a * m + kk] + wk[a * L + kk];
            v[a * m + kk] = v[a * m + kk] + wk[a * L + m + kk];
          }
      }
      double chk = 0.0;
      for (int i = 0; i < n * m; ++i) chk += q[i] + v[i] + tau[i];
      if (!std::isfinite(chk)) {
        events.push_back({4, -1, t + h, 0.0});
        ++k;
        return {4, k - start_k};
      }
      // y_{k+1} = [q, qd][:p] + noise (Scenario._run.measure)
      const double* zk = Z + size_t(k + 1) * n * p;
      for (int a = 0; a < n; ++a)
        for (int i = 0; i < p; ++i) {
          const double x = i < m ? q[a * m + i] : v[a * m + i - m];
          y[a * p + i] = x + zk[a * p + i];
        }
    }
    return {0, k - start_k};
  }
};

}  // namespace noisesel
