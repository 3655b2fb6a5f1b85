// Saved and serialized states of a follower FMU (fmu.hpp): a versioned, checksummed layout of named
// fields; on restore, every field is checked against the instance before the engine may use it.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "fmu.hpp"

namespace nsfmu {

namespace {

constexpr char kMagic[8] = {'n', 's', 'e', 'l', 'F', 'M', 'U', 's'};
constexpr uint32_t kStateVersion = 2;  // bump when the fields of Instance::state_fields change

std::vector<double> as_doubles(const std::vector<double>& x) { return x; }
std::vector<double> as_doubles(long x) { return {double(x)}; }
std::vector<double> as_doubles(int x) { return {double(x)}; }
void from_doubles(const std::vector<double>& v, std::vector<double>& x) { x = v; }
void from_doubles(const std::vector<double>& v, long& x) {
  x = v.size() == 1 ? long(std::clamp(v[0], -9e15, 9e15)) : -1;  // -1: refused by invariant_problem
}
void from_doubles(const std::vector<double>& v, int& x) { x = v.size() == 1 ? int(std::clamp(v[0], -2e9, 2e9)) : -1; }

void put_bytes(std::vector<char>& out, const void* p, size_t n) {
  const char* c = static_cast<const char*>(p);
  out.insert(out.end(), c, c + n);
}

// FNV-1a over the payload: a corrupted buffer is refused before any value is read.  It detects
// accidents, not a crafted buffer: restore range-checks every field.
uint64_t checksum(const char* p, size_t n) {
  uint64_t h = 1469598103934665603ull;
  for (size_t i = 0; i < n; ++i) {
    h ^= uint8_t(p[i]);
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace

void Snapshot::take(Engine& e) {
  parts.clear();
  e.state_fields([&](const char*, auto& x) { parts.push_back(as_doubles(x)); });
}

void Snapshot::give(Engine& e) const {
  size_t i = 0;
  e.state_fields([&](const char*, auto& x) {
    if (i < parts.size()) from_doubles(parts[i], x);
    ++i;
  });
}

std::vector<char> serialize(const SavedState& st) {
  std::vector<char> out;
  put_bytes(out, kMagic, sizeof kMagic);
  put_bytes(out, &kStateVersion, sizeof kStateVersion);
  auto put_str = [&](const std::string& s) {
    const uint32_t n = uint32_t(s.size());
    put_bytes(out, &n, sizeof n);
    put_bytes(out, s.data(), n);
  };
  put_str(st.guid);
  const uint32_t nf = uint32_t(st.fields.size());
  put_bytes(out, &nf, sizeof nf);
  for (const auto& f : st.fields) {
    put_str(f.first);
    const uint64_t cnt = f.second.size();
    put_bytes(out, &cnt, sizeof cnt);
    put_bytes(out, f.second.data(), cnt * sizeof(double));
  }
  // trailer: the payload's checksum, then the total length (catches truncation and padding)
  const uint64_t sum = checksum(out.data(), out.size());
  put_bytes(out, &sum, sizeof sum);
  const uint64_t total = out.size() + sizeof(uint64_t);
  put_bytes(out, &total, sizeof total);
  return out;
}

// Every read is checked against the end of the payload (before the trailer); nothing is allocated
// from an unchecked count.
std::string deserialize(const char* buf, size_t size, SavedState& st) {
  constexpr size_t kHead = sizeof kMagic + sizeof(uint32_t), kTrail = 2 * sizeof(uint64_t);
  if (size < kHead + kTrail || std::memcmp(buf, kMagic, sizeof kMagic) != 0)
    return "the buffer is not a serialized noisesel FMU state";
  uint32_t version = 0;
  std::memcpy(&version, buf + sizeof kMagic, sizeof version);
  if (version != kStateVersion)
    return "the serialized state has version " + std::to_string(version) + "; this FMU reads version " +
           std::to_string(kStateVersion);
  uint64_t total = 0, sum = 0;
  std::memcpy(&total, buf + size - sizeof total, sizeof total);
  if (total != size)
    return "the serialized state is truncated or padded (" + std::to_string(size) + " bytes, its trailer says " +
           std::to_string(total) + ")";
  const size_t end = size - kTrail;
  std::memcpy(&sum, buf + end, sizeof sum);
  if (sum != checksum(buf, end)) return "the serialized state is corrupted (checksum mismatch)";
  size_t pos = kHead;
  auto take = [&](void* dst, size_t n) {
    if (pos > end || n > end - pos) return false;
    std::memcpy(dst, buf + pos, n);
    pos += n;
    return true;
  };
  auto take_str = [&](std::string& s) {
    uint32_t n = 0;
    if (!take(&n, sizeof n) || n > 4096 || n > end - pos) return false;
    s.assign(buf + pos, n);
    pos += n;
    return true;
  };
  if (!take_str(st.guid)) return "the serialized state is corrupted (its GUID)";
  uint32_t nf = 0;
  if (!take(&nf, sizeof nf) || nf > 4096) return "the serialized state is corrupted (its field count)";
  for (uint32_t i = 0; i < nf; ++i) {
    std::string name;
    uint64_t cnt = 0;
    if (!take_str(name) || !take(&cnt, sizeof cnt) || cnt > (end - pos) / sizeof(double))
      return "the serialized state is corrupted (field " + std::to_string(i + 1) + ")";
    std::vector<double> v(static_cast<size_t>(cnt));
    if (!take(v.data(), size_t(cnt) * sizeof(double))) return "the serialized state is corrupted (field " + name + ")";
    st.fields.emplace_back(std::move(name), std::move(v));
  }
  if (pos != end) return "the serialized state is corrupted (trailing bytes)";
  return "";
}

// everything that evolves, for fmi2GetFMUstate / fmi2SetFMUstate: f(name, vector<double>&)
template <class F>
void Instance::state_fields(F&& f) {
  std::vector<double> scal = {double(k), t0, double(observed), double(acted), double(obs_taken), double(act_taken)};
  f("instance", scal);
  f("parameters", par);
  f("y", y); f("leader", lead); f("neighbors", nbr); f("tau", tau); f("message", msg); f("estimate", est);
  f("selection", sel);
  eng->state_fields([&](const char* nm, auto& x) {
    std::vector<double> v = as_doubles(x);
    f(std::string("engine.") + nm, v);
    from_doubles(v, x);
  });
  for (size_t i = 0; i < before_observe.parts.size(); ++i)
    f("before_observe." + std::to_string(i), before_observe.parts[i]);
  for (size_t i = 0; i < before_act.parts.size(); ++i) f("before_act." + std::to_string(i), before_act.parts[i]);
  if (scal.size() == 6) {
    k = std::isfinite(scal[0]) ? long(std::clamp(scal[0], -1.0, 9e15)) : -1;
    t0 = scal[1];
    observed = scal[2] > 0;
    acted = scal[3] > 0;
    obs_taken = scal[4] > 0;
    act_taken = scal[5] > 0;
  }
}

SavedState Instance::save() {
  SavedState st;
  st.guid = exported.guid;
  if (before_observe.parts.empty()) before_observe.take(*eng);
  if (before_act.parts.empty()) before_act.take(*eng);
  state_fields([&](const std::string& nm, std::vector<double>& x) { st.fields.emplace_back(nm, x); });
  return st;
}

// What a restored state must satisfy before the engine may index with it ("" when it does): the
// instance's counters and flags, the sizes of its arrays, and the engine's state and both snapshots
// (each given to the engine in turn, checked, and the engine's own state put back).
std::string Instance::invariant_problem() {
  if (!(k >= 0 && double(k) <= 9e15)) return "the step count";
  if (!std::isfinite(t0)) return "the start time";
  const size_t um = size_t(m), nb = neighbors.size();
  if (y.size() != size_t(p) || lead.size() != 3 * um || nbr.size() != nb * 4 * um || tau.size() != um ||
      msg.size() != 4 * um || est.size() != 2 * um || sel.size() != nb * um)
    return "the size of an input or output";
  std::string why = eng->invariant_problem();
  if (!why.empty()) return why;
  Snapshot own;
  own.take(*eng);
  for (const Snapshot* snap : {&before_observe, &before_act}) {
    if (snap->parts.empty()) continue;
    if (snap->parts.size() != own.parts.size()) { why = "the size of a snapshot"; break; }
    snap->give(*eng);
    why = eng->invariant_problem();
    if (!why.empty()) { why = "a snapshot: " + why; break; }
  }
  own.give(*eng);
  return why;
}

Status Instance::restore(const SavedState& st) {
  if (st.guid != exported.guid) return error("the state belongs to another FMU (GUID " + st.guid + ")");
  auto field = [&](const std::string& nm) -> const std::vector<double>* {
    for (const auto& pr : st.fields)
      if (pr.first == nm) return &pr.second;
    return nullptr;
  };
  const auto* pars = field("parameters");
  if (!pars || pars->size() != par.size()) return error("the state's parameters do not fit this FMU");
  for (const auto& pr : st.fields)
    for (double x : pr.second)
      if (!std::isfinite(x)) return error("the state is corrupted: field " + pr.first + " is not finite");
  // the parameters first: they decide the shapes (the window length) of everything else
  std::vector<double> keep = par;
  par = *pars;
  if (configure() != kOK) {
    par = keep;
    return kError;
  }
  before_observe.take(*eng);
  before_act.take(*eng);
  std::string bad;
  state_fields([&](const std::string& nm, std::vector<double>& x) {
    const auto* v = field(nm);
    if (!v || v->size() != x.size()) {
      if (bad.empty()) bad = nm;
      return;
    }
    x = *v;
  });
  if (!bad.empty()) return fail("the state does not fit this FMU: field " + bad);
  const std::string why = invariant_problem();
  if (!why.empty()) return fail("the state is corrupted: " + why);
  mode = Mode::Stepping;
  return kOK;
}

}  // namespace nsfmu
