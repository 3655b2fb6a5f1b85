// Neighbour selection (eqs. 16-17) and the NTSM law (eqs. 18-21) for one receiver, as the Python engine's
// noisesel/components/selection.py noise_threshold_weights and kernels.ntsm_law compute them.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "config.hpp"
#include "linalg.hpp"

namespace noisesel {

struct LawSettings {
  Bae bae = Bae::Std;
  double bae_scale = 1.0;
  double phi = 0.0;          // the boundary layer
  double ff_gain = 1.0;      // the neighbours' acceleration feedforward
  bool fallback_all = true;  // a joint with D = 0 and no leader link uses every neighbour
  bool match_gain = false;   // the switching amplitude of every neighbour, (B^ae_all + kappa)/D_all
  explicit LawSettings(const EngineConfig& c)
      : bae(c.controller_bae), bae_scale(c.controller_bae_scale), phi(c.controller_boundary_layer),
        ff_gain(c.ff_gain()), fallback_all(c.controller_no_reference == NoReference::AllNeighbors),
        match_gain(c.controller_kappa_matching) {}
  LawSettings() = default;
};

// eq. (16): the weight of a neighbour's joint from its noise level x and the threshold xi,
// (1 - x)(sgn(xi - x) + 1)/2 under the threshold policy, 1 for all neighbours
inline double selection_weight(SelectionKind kind, double x, double xi) {
  if (kind == SelectionKind::AllNeighbors) return 1.0;
  return (1.0 - x) * (sgn(xi - x) + 1.0) / 2.0;
}

// The weights one receiver gives the senders cols[0 .. ncols) (those it hears in some phase) from
// their noise levels nl[j * stride + k], into omega_row (n_net, m), which holds the previous weights.  Returns whether any changed;
// each is stored even when equal, so that its bits (the sign of a zero) are the reference's.
// With readmit (m, or null: no hysteresis) a joint whose held weight is 0 stays at 0 while its noise level
// is at least readmit[k] (selection._HysteresisPolicy).
inline bool select_weights(SelectionKind kind, const double* xi, const double* readmit, int m, const double* nl,
                           int stride, const int* cols, int ncols, double* omega_row) {
  bool changed = false;
  for (int ci = 0; ci < ncols; ++ci) {
    const int j = cols[ci];
    for (int kk = 0; kk < m; ++kk) {
      const double x = kind == SelectionKind::AllNeighbors ? 0.0 : nl[j * stride + kk];
      double& held = omega_row[size_t(j) * m + kk];
      const bool stay_out = readmit != nullptr && held == 0.0 && x >= readmit[kk];
      const double om = stay_out ? 0.0 : selection_weight(kind, x, kind == SelectionKind::AllNeighbors ? 0.0 : xi[kk]);
      if (!(held == om)) changed = true;
      held = om;
    }
  }
  return changed;
}

// W-MSR (selection.wmsr_weights): per joint, of the neighbours cols[0 .. ncols) (those it hears now), the F
// whose q is largest above the receiver's own and the F smallest below it get the weight 0, ties broken by
// the lower index; every other sender it hears in some phase (hears[0 .. nhears)) keeps the weight 1.
// q (n_net, m) the heard positions, own (m) the receiver's own.  Returns whether any weight changed.
inline bool wmsr_weights(int F, int m, const double* q, const double* own, const int* cols, int ncols,
                         const int* hears, int nhears, double* omega_row) {
  bool changed = false;
  auto store = [&](int j, int kk, double w) {
    double& held = omega_row[size_t(j) * m + kk];
    if (!(held == w)) changed = true;
    held = w;
  };
  thread_local std::vector<int> above, below;
  above.resize(size_t(ncols));
  below.resize(size_t(ncols));
  for (int kk = 0; kk < m; ++kk) {
    for (int ci = 0; ci < nhears; ++ci) store(hears[ci], kk, 1.0);
    int na = 0, nb = 0;
    const double x = own[kk];
    for (int ci = 0; ci < ncols; ++ci) {
      const int j = cols[ci];
      const double v = q[size_t(j) * m + kk];
      if (v > x) above[size_t(na++)] = j;
      else if (v < x) below[size_t(nb++)] = j;
    }
    auto value = [&](int j) { return q[size_t(j) * m + kk]; };
    std::stable_sort(above.begin(), above.begin() + na, [&](int a, int b) { return value(a) > value(b); });
    std::stable_sort(below.begin(), below.begin() + nb, [&](int a, int b) { return value(a) < value(b); });
    for (int i = 0; i < std::min(F, na); ++i) store(above[size_t(i)], kk, 0.0);
    for (int i = 0; i < std::min(F, nb); ++i) store(below[size_t(i)], kk, 0.0);
  }
  return changed;
}

// The receiver-side consistency test (noisesel/model/consistency.py): for k message streams, the last
// message, the ring of the last W squared innovations and their running total, per joint (Innovations).
struct Innovations {
  int W = 0, k = 0, m = 0;
  std::vector<double> last;   // (3, k, m) q, qd, qdd of the previous message
  std::vector<double> ring;   // (W, k, m)
  std::vector<double> total;  // (k, m)

  void reset(int W_, int k_, int m_) {
    W = W_; k = k_; m = m_;
    last.assign(size_t(3) * k * m, 0.0);
    ring.assign(size_t(W) * k * m, 0.0);
    total.assign(size_t(k) * m, 0.0);
  }
  bool sized() const {
    const size_t km = size_t(k) * size_t(m);
    return last.size() == 3 * km && ring.size() == size_t(W) * km && total.size() == km;
  }
  // the messages q, qd, qdd (k, m), the count-th (0: the first, which has no innovation) (Innovations.push)
  void push(long count, double h, const double* q, const double* qd, const double* qdd) {
    const size_t km = size_t(k) * m;
    if (count > 0) {
      const double c2 = 0.5 * h * h;
      double* slot = &ring[size_t((count - 1) % W) * km];
      for (size_t i = 0; i < km; ++i) {
        const double pred = last[i] + h * last[km + i] + c2 * last[2 * km + i];
        const double nu = q[i] - pred;
        const double sq = nu * nu;
        total[i] = (total[i] - slot[i]) + sq;
        slot[i] = sq;
      }
    }
    std::copy(q, q + km, last.begin());
    std::copy(qd, qd + km, last.begin() + long(km));
    std::copy(qdd, qdd + km, last.begin() + long(2 * km));
  }
};

// ConsistencyMemory: every sender's heard stream (n_net), each local receiver's own (n), the innovations held
struct Consistency {
  Innovations heard, own;
  long count = -1;

  void reset(int W, int n_net, int n, int m) {
    heard.reset(W, n_net, m);
    own.reset(W, n, m);
    count = -1;
  }
  // this step's messages: heard (n_net, m) each, and the receivers' own as sent (n, m) each (remember)
  void remember(double h, const double* q, const double* qd, const double* qdd, const double* own_q,
                const double* own_qd, const double* own_qdd) {
    ++count;
    heard.push(count, h, q, qd, qdd);
    own.push(count, h, own_q, own_qd, own_qdd);
  }
  // 1 when local receiver a finds sender j's joint kk consistent, else 0 (consistent); every sender passes
  // until the window is full
  double pass(int a, int j, int kk, double high, double low) const {
    if (count < heard.W) return 1.0;
    const double mine = own.total[size_t(a) * own.m + kk], theirs = heard.total[size_t(j) * heard.m + kk];
    return (theirs <= high * mine && theirs >= low * mine) ? 1.0 : 0.0;
  }
};

// The consistency policy's weights for one receiver: the test's 1 or 0, times eq. (16)-(17)'s weight when
// xi is given (the combination).  Returns whether any weight changed.
inline bool consistency_weights(const Consistency& c, int a, double high, double low, const double* xi, int m,
                                const double* nl, int stride, const int* cols, int ncols, double* omega_row) {
  bool changed = false;
  for (int ci = 0; ci < ncols; ++ci) {
    const int j = cols[ci];
    for (int kk = 0; kk < m; ++kk) {
      double om = c.pass(a, j, kk, high, low);
      if (xi != nullptr) om = om * selection_weight(SelectionKind::NoiseThreshold, nl[j * stride + kk], xi[kk]);
      double& held = omega_row[size_t(j) * m + kk];
      if (!(held == om)) changed = true;
      held = om;
    }
  }
  return changed;
}

// Huber's weights (selection._HuberPolicy) for one receiver: min(1, c sigma / |q_j - q_own|) per joint with
// sigma = sqrt(max(omega_j, 0) + max(omega_own, 0)); q (n_net, m) the heard positions, own (m) the receiver's
// own q, nl[j * stride + kk] the heard noise levels, own_nl (m) its own.  Returns whether any weight changed.
inline bool huber_weights(double c, int m, const double* q, const double* own, const double* nl, int stride,
                          const double* own_nl, const int* cols, int ncols, double* omega_row) {
  bool changed = false;
  for (int ci = 0; ci < ncols; ++ci) {
    const int j = cols[ci];
    for (int kk = 0; kk < m; ++kk) {
      const double scale = std::sqrt(std::max(nl[j * stride + kk], 0.0) + std::max(own_nl[kk], 0.0));
      const double resid = std::fabs(q[size_t(j) * m + kk] - own[kk]);
      const double w = resid > c * scale ? c * scale / resid : 1.0;
      double& held = omega_row[size_t(j) * m + kk];
      if (!(held == w)) changed = true;
      held = w;
    }
  }
  return changed;
}

// One receiver's inputs to the law.
struct LawInputs {
  const double* Arow;                 // (n_net) its row of A in this phase
  const int* cols;                    // the nonzero entries of Arow, in index order
  int ncols;
  const double* omega_row;            // (n_net, m) the weights it holds
  const double *msg_q, *msg_qd, *nb_qdd;  // (n_net, m) the messages it acts on
  const double *q, *qd;               // (m) its own signals
  const double* qdd_var;              // (m) its own predicted acceleration variance
  double b;                           // its leader link
  const double* lead;                 // (3m) the leader's q0, qd0, qdd0
  double alpha, beta, kappa;
};

// The commanded acceleration D^-1 u (m) and the sliding variable s (m) of eqs. (18)-(21)
// (kernels.ntsm_law).  The sums run over the nonzero links only, in index order: a zero link adds
// exactly zero, so this is the dense sum of the reference without its O(n) scan.
inline void ntsm_law(const LawSettings& ls, int m, const LawInputs& in, double* acc, double* s_out) {
  const double *q0 = in.lead, *qd0 = in.lead + m, *qdd0 = in.lead + 2 * m;
  double Dk[64], ek[64], edk[64], ffk[64], nbk[64];
  bool dead[64];
  const double* om = in.omega_row;
  for (int kk = 0; kk < m; ++kk) {
    double dsum = 0.0, e = 0.0, ed = 0.0, ff = 0.0;
    for (int ci = 0; ci < in.ncols; ++ci) {
      const int j = in.cols[ci];
      const double wij = in.Arow[j] * om[j * m + kk];
      dsum += wij;
      e -= wij * in.msg_q[j * m + kk];
      ed -= wij * in.msg_qd[j * m + kk];
      ff += wij * in.nb_qdd[j * m + kk];
    }
    if (dsum <= 0.0 && in.b <= 0.0 && ls.fallback_all) {
      for (int ci = 0; ci < in.ncols; ++ci) {
        const int j = in.cols[ci];
        const double wij = in.Arow[j];
        dsum += wij;
        e -= wij * in.msg_q[j * m + kk];
        ed -= wij * in.msg_qd[j * m + kk];
        ff += wij * in.nb_qdd[j * m + kk];
      }
    }
    const double neighbours = dsum;
    dsum += in.b;
    ek[kk] = dsum * in.q[kk] + e - in.b * q0[kk];
    edk[kk] = dsum * in.qd[kk] + ed - in.b * qd0[kk];
    ffk[kk] = ls.ff_gain * ff + in.b * qdd0[kk];
    Dk[kk] = dsum;
    dead[kk] = dsum <= 0.0;
    nbk[kk] = neighbours;
  }
  double bae = 0.0;
  for (int kk = 0; kk < m; ++kk) {
    if (!dead[kk]) {
      if (ls.bae == Bae::Std) bae += nbk[kk] * std::sqrt(in.qdd_var[kk]);
      else if (ls.bae == Bae::Variance) bae += nbk[kk] * in.qdd_var[kk];
    }
  }
  const double bae_i = ls.bae_scale * bae;
  double amp = 0.0;  // kernels.ntsm_law's match_gain: (B^ae with Omega = I + kappa) / (sum_j a_ij + b_i)
  if (ls.match_gain) {
    double a_all = 0.0;
    for (int ci = 0; ci < in.ncols; ++ci) a_all += in.Arow[in.cols[ci]];
    const double d_all = a_all + in.b;
    double bae_all = 0.0;
    if (d_all > 0.0) {
      for (int kk = 0; kk < m; ++kk) {
        if (ls.bae == Bae::Std) bae_all += a_all * std::sqrt(in.qdd_var[kk]);
        else if (ls.bae == Bae::Variance) bae_all += a_all * in.qdd_var[kk];
      }
      amp = (ls.bae_scale * bae_all + in.kappa) / d_all;
    }
  }
  for (int kk = 0; kk < m; ++kk) {
    const double s = ek[kk] + in.beta * spow(edk[kk], in.alpha);       // eq. (20)
    s_out[kk] = s;
    const double sw = ls.phi > 0.0 ? std::min(1.0, std::max(-1.0, s / ls.phi)) : sgn(s);
    if (ls.match_gain) {
      const double u = -spow(edk[kk], 2.0 - in.alpha) / (in.alpha * in.beta) + ffk[kk];
      acc[kk] = dead[kk] ? 0.0 : u / Dk[kk] - amp * sw;
    } else {
      const double u = -spow(edk[kk], 2.0 - in.alpha) / (in.alpha * in.beta) + ffk[kk] - (bae_i + in.kappa) * sw;
      acc[kk] = dead[kk] ? 0.0 : u / Dk[kk];
    }
  }
}

}  // namespace noisesel
