// The plant's template (plant.hpp), included by the kernels_m<M>.cpp files that instantiate it.
#pragma once

#include "linalg.hpp"
#include "plant.hpp"

namespace noisesel {

template <int M>
void plant_step(const PlantSettings& s, dyn::Data& d, Scratch& sc, double* q, double* v, const double* tau,
                int m_) {
  const int m = fixed_or<M>(m_);
  const double pdt = s.h / s.substeps;
  const int stages = s.tab.stages();
  double yq[64], yv[64], nq[64], nv[64];
  std::vector<std::vector<double>>& KQ = sc.KQ;
  std::vector<std::vector<double>>& KV = sc.KV;
  double* qs = sc.qs.data();
  double* vs = sc.vs.data();
  for (int kk = 0; kk < m; ++kk) { yq[kk] = q[kk]; yv[kk] = v[kk]; }
  for (int sub = 0; sub < s.substeps; ++sub) {
    for (int st = 0; st < stages; ++st) {
      if (st == 0) {
        for (int kk = 0; kk < m; ++kk) { qs[kk] = yq[kk]; vs[kk] = yv[kk]; }
      } else {
        const double* row = &s.tab.a[size_t(st) * stages];
        combine<M>(yq, m, pdt, row, st, KQ, qs);
        combine<M>(yv, m, pdt, row, st, KV, vs);
      }
      for (int kk = 0; kk < m; ++kk) KQ[size_t(st)][size_t(kk)] = vs[kk];
      dyn::aba(d, qs, vs, tau, KV[size_t(st)].data());  // as abaInParallel
    }
    combine<M>(yq, m, pdt, s.tab.b.data(), stages, KQ, nq);
    combine<M>(yv, m, pdt, s.tab.b.data(), stages, KV, nv);
    for (int kk = 0; kk < m; ++kk) { yq[kk] = nq[kk]; yv[kk] = nv[kk]; }
  }
  for (int kk = 0; kk < m; ++kk) {
    q[kk] = yq[kk];
    v[kk] = yv[kk];
  }
}

}  // namespace noisesel

// The explicit instantiations of one joint count's kernels (kernels_m<M>.cpp): M and P = M or 2M.
#define NOISESEL_INSTANTIATE_KERNELS(M, P2)                                                                   \
  template bool predict<M>(const Filter&, dyn::Data&, Scratch&, Events&, const AgentFilter&, double);        \
  template bool update<M, M>(const Filter&, Scratch&, double*, double*, const double*, const double*, double*, \
                             double*, double*);                                                              \
  P2(template bool update<M, 2 * M>(const Filter&, Scratch&, double*, double*, const double*, const double*, \
                                    double*, double*, double*);)                                             \
  template void plant_step<M>(const PlantSettings&, dyn::Data&, Scratch&, double*, double*, const double*, int);
#define NOISESEL_WITH(...) __VA_ARGS__
#define NOISESEL_WITHOUT(...)
