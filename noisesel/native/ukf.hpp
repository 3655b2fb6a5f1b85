// The continuous-discrete UKF of section 3.1 for one agent (noisesel/model/ukf.py CDUKF, noisesel/model/kernels.py):
// the moment ODEs (8)-(9) over one sensor period, and the linear measurement update.
//
// The hot functions take a template size M (the joint count when it is one of the sizes compiled
// in, else 0 for "given at run time"): the same code either way, the same operations in the same
// order, so the same rounding; a fixed size only lets the compiler unroll the short loops.  They are
// instantiated once each, in kernels_m<M>.cpp (see the extern declarations at the end).
#pragma once

#include <mutex>
#include <type_traits>
#include <vector>

#include "config.hpp"
#include "dynamics.hpp"

namespace noisesel {

// the joint counts with compile-time kernels: the Omni's 3 and the common 6
constexpr int kSizedJoints[] = {3, 6};

// A numerical warning or a divergence, reported to the front end.
enum class EventKind : int {
  CovarianceRepaired,     // lost positive definiteness; eigenvalues floored (a warning)
  CovarianceNotFinite,    // the filter's covariance is not finite (a divergence)
  InnovationSingular,     // the innovation covariance is not positive definite
  PriorNotFinite,         // the prior covariance before an update is not finite
  PlantNotFinite,         // a plant's state is not finite
};
template <> struct EnumNames<EventKind> {
  static constexpr std::array<const char*, 5> names{"covariance-repaired", "covariance-not-finite",
                                                    "innovation-singular", "prior-not-finite", "plant-not-finite"};
};

struct Event {
  EventKind kind;
  int agent;     // 0-based local agent, -1 for the plants
  double t;
  double value;  // the smallest eigenvalue, for a repair
};

// Events from several threads (a repair inside a parallel step)
class Events {
 public:
  void push(const Event& e) {
    std::lock_guard<std::mutex> lock(mu_);
    list_.push_back(e);
  }
  std::vector<Event>& list() { return list_; }  // read between steps only
  const std::vector<Event>& list() const { return list_; }
  void clear() { list_.clear(); }

 private:
  std::mutex mu_;
  std::vector<Event> list_;
};

// The filter's settings, derived once from the configuration.
struct Filter {
  int m = 0, L = 0, p = 0, N = 0;      // joints, states, measured channels, sigma points (2L + 1)
  UnscentedWeights w;                  // eqs. (5)-(6)
  Tableau tab;
  int substeps = 1;
  double h = 1e-3;
  bool sqrt_form = false;              // cov holds the lower factor S of P = S S^T
  bool shared_q = false;               // one M^-1(q) for the sigma points that share the mean's q
  std::vector<double> zeros;           // (L) the square-root form's rate has no V (its linear flow takes it)
  Filter() = default;
  Filter(const EngineConfig& c, int m_);
};

// Per-thread work arrays: nothing is allocated in the hot loop.
struct Scratch {
  std::vector<double> S, A, cross, ms, Ps, newm, newP, am, av, acc_hat, acc_var;
  std::vector<std::vector<double>> km, kP, KQ, KV;  // filter stages; plant stages
  std::vector<double> Py, PxyT, G, Kt, post;        // the update
  std::vector<double> D, rowsum, rowsum2;           // opposite-point differences; row sums
  std::vector<double> dPs, Ys, Ms, Gt, hv;          // the square-root form
  std::vector<double> qs, vs, ts, nl, Minv;         // one sigma point; C qd + g; M^-1 (m, m)
  void resize(int m, int L, int N, int stages, int p_stages);
  bool fits(int L, int stages, int p_stages) const {
    return int(km.size()) == stages && int(KQ.size()) == p_stages && int(S.size()) == L * L;
  }
};

// One agent's filter arrays (views into the engine's state).
struct AgentFilter {
  double* mean;          // (L)
  double* cov;           // (L, L): P, or its factor S
  const double* tau;     // (m) the torque held over the interval
  const double* V;       // (L) the process-noise density
  double* qdd_hat;       // (m) out: the predicted acceleration over the interval
  double* qdd_var;       // (m) out: its variance
  int agent;             // 0-based, for events
};

// eqs. (8)-(9) over one sensor period h from t (CDUKF.predict); false when the covariance is not finite
template <int M>
bool predict(const Filter& f, dyn::Data& d, Scratch& sc, Events& ev, const AgentFilter& a, double t);

// the linear update of one agent with y (p) and R (p) (kernels.linear_update, kernels.sqrt_update):
// innovation (p), correction (L) and hph = diag(H P- H^T) (p) are written; false when the innovation
// covariance is not positive definite
template <int M, int P>
bool update(const Filter& f, Scratch& sc, double* mean, double* cov, const double* y, const double* R,
            double* innovation, double* correction, double* hph);
bool sqrt_update(const Filter& f, Scratch& sc, double* mean, double* S, const double* y, const double* R,
                 double* innovation, double* correction, double* hph);

// P0 at the first measurement (CDUKF.initial): diag(R0 on the measured channels, ivv on the others),
// or its factor in the square-root form
void initial_covariance(const Filter& f, const double* R0, double ivv, double* cov);

// Eigenvalue flooring of a covariance that lost positive definiteness (ukf.safe_cholesky): P is
// symmetrised and its eigenvalues lifted to 1e-12 of the largest (that floor in *floor_used);
// returns the smallest eigenvalue before.
double floor_eigenvalues(double* P, int L, double* floor_used);

// f(std::integral_constant<int, M>) with M = m when m is one of kSizedJoints, else M = 0
template <class F>
decltype(auto) with_size(int m, F&& fn) {
  switch (m) {
    case 3: return fn(std::integral_constant<int, 3>{});
    case 6: return fn(std::integral_constant<int, 6>{});
    default: return fn(std::integral_constant<int, 0>{});
  }
}

#define NOISESEL_UKF_EXTERN(M)                                                                                 \
  extern template bool predict<M>(const Filter&, dyn::Data&, Scratch&, Events&, const AgentFilter&, double); \
  extern template bool update<M, M>(const Filter&, Scratch&, double*, double*, const double*, const double*,  \
                                    double*, double*, double*);                                              \
  extern template bool update<M, 2 * M>(const Filter&, Scratch&, double*, double*, const double*,            \
                                        const double*, double*, double*, double*);
NOISESEL_UKF_EXTERN(0)
NOISESEL_UKF_EXTERN(3)
NOISESEL_UKF_EXTERN(6)
#undef NOISESEL_UKF_EXTERN

}  // namespace noisesel
