// The communication graph as the core walks it (noisesel/model/graph.py Graph): its phases, the local agents'
// rows of A, and the index of their nonzero links, built once.
#pragma once

#include <algorithm>
#include <vector>

#include "config.hpp"

namespace noisesel {

struct Topology {
  int n = 0, n_net = 0, S = 0;
  std::vector<double> times;   // (S) the phases' start times
  std::vector<double> adj;     // (S, n, n_net)
  std::vector<double> b;       // (n) leader links
  // per phase s and local agent i, the agents it hears: cols[s][i]; per agent, those it hears in any
  // phase: cols_any[i]; per phase and agent j of the network, the local agents that hear it: rows[s][j]
  std::vector<std::vector<std::vector<int>>> cols, rows;
  std::vector<std::vector<int>> cols_any;

  Topology() = default;
  explicit Topology(const EngineConfig& c)
      : n(c.n), n_net(c.n_net), S(c.phases()), times(c.graph_times), adj(c.graph_adjacency), b(c.graph_leader) {
    cols.assign(size_t(S), std::vector<std::vector<int>>(size_t(n)));
    rows.assign(size_t(S), std::vector<std::vector<int>>(size_t(n_net)));
    cols_any.assign(size_t(n), {});
    for (int s = 0; s < S; ++s)
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n_net; ++j)
          if (at(s, i, j) != 0.0) {
            cols[size_t(s)][size_t(i)].push_back(j);
            rows[size_t(s)][size_t(j)].push_back(i);
          }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n_net; ++j)
        for (int s = 0; s < S; ++s)
          if (at(s, i, j) != 0.0) {
            cols_any[size_t(i)].push_back(j);
            break;
          }
  }

  double at(int s, int i, int j) const { return adj[(size_t(s) * n + size_t(i)) * n_net + size_t(j)]; }
  const double* row(int s, int i) const { return &adj[(size_t(s) * n + size_t(i)) * n_net]; }

  // Graph.phase: the last phase whose start time is <= t
  int phase_at(double t) const {
    const auto it = std::upper_bound(times.begin(), times.end(), t);
    return it == times.begin() ? 0 : int(it - times.begin()) - 1;
  }
};

}  // namespace noisesel
