// Reading an FMU's resources (fmu.hpp): bounded, regular files only, every count checked.
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include "fmu.hpp"

namespace nsfmu {

namespace {

// the size of a regular file at path, or throws (a device, a folder, /dev/zero, a missing file)
size_t regular_size(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw std::runtime_error("cannot read " + path + ": " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) throw std::runtime_error(path + " is not a regular file");
  return size_t(st.st_size);
}

}  // namespace

bool is_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

std::string read_file(const std::string& path, size_t max_bytes) {
  const size_t size = regular_size(path);
  if (size > max_bytes)
    throw std::runtime_error(path + " holds " + std::to_string(size) + " bytes, more than the " +
                             std::to_string(max_bytes) + " this FMU reads");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::string out(size, '\0');
  in.read(out.data(), std::streamsize(size));
  if (size_t(in.gcount()) != size || in.peek() != std::char_traits<char>::eof())
    throw std::runtime_error(path + " changed while it was read");
  return out;
}

std::vector<double> read_table(const std::string& path, size_t count) {
  if (count > kMaxResourceBytes * 16 / sizeof(double))
    throw std::runtime_error(path + ": a table of " + std::to_string(count) + " numbers is too large");
  const size_t size = regular_size(path);
  if (size != count * sizeof(double))
    throw std::runtime_error(path + " does not hold the " + std::to_string(count) + " numbers its settings announce");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<double> v(count);
  in.read(reinterpret_cast<char*>(v.data()), std::streamsize(count * sizeof(double)));
  if (size_t(in.gcount()) != count * sizeof(double))
    throw std::runtime_error(path + " does not hold the " + std::to_string(count) + " numbers its settings announce");
  return v;
}

std::string precise(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

std::string path_from_uri(const char* uri) {
  std::string s = uri ? uri : "";
  if (s.rfind("file://", 0) == 0) s = s.substr(7);
  else if (s.rfind("file:", 0) == 0) s = s.substr(5);
  if (s.rfind("localhost/", 0) == 0) s = s.substr(9);
  std::string out;  // percent-decoding
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      out += char(std::strtol(s.substr(i + 1, 2).c_str(), nullptr, 16));
      i += 2;
    } else {
      out += s[i];
    }
  }
  while (out.size() > 1 && out.back() == '/') out.pop_back();
  return out;
}

// ------------------------------------------------------------------ follower.txt, plant.txt, leader.txt
const std::vector<double>& PartSettings::at(const std::string& key) const {
  auto it = values.find(key);
  if (it == values.end()) throw std::runtime_error(file + " has no entry '" + key + "'");
  return it->second;
}

double PartSettings::num(const std::string& key) const {
  const auto& v = at(key);
  if (v.size() != 1) throw std::runtime_error(file + " entry '" + key + "' must hold one number");
  return v[0];
}

long PartSettings::whole(const std::string& key, long lo, long hi) const {
  const double x = num(key);
  if (!(x == std::floor(x) && x >= double(lo) && x <= double(hi)))
    throw std::runtime_error(file + " entry '" + key + "' = " + precise(x) + " must be a whole number in [" +
                             std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return long(x);
}

namespace {
// a value reference as follower.txt states it: a whole number below kMaxVr (an FMU of noisesel has a few
// hundred variables; istream would wrap a negative one into a huge unsigned)
constexpr long long kMaxVr = 1000000;
unsigned checked_vr(long long vr, const std::string& where) {
  if (vr < 0 || vr >= kMaxVr)
    throw std::runtime_error(where + ": value reference " + std::to_string(vr) + " is outside [0, " +
                             std::to_string(kMaxVr) + ")");
  return unsigned(vr);
}
}  // namespace

PartSettings read_settings(const std::string& path) {
  const std::string text = read_file(path);
  PartSettings s;
  s.file = path.substr(path.find_last_of('/') + 1);
  std::istringstream in(text);
  std::string line;
  int lineno = 0;
  std::set<unsigned> vrs, vrs3;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    const std::string where = s.file + ":" + std::to_string(lineno);
    if (key.empty()) continue;
    if (key == "guid") {
      ls >> s.guid;
    } else if (key == "var") {
      PartSettings::Var v;
      long long vr = -1;
      if (!(ls >> vr >> v.group >> v.offset >> v.name)) throw std::runtime_error(where + ": a malformed var line");
      v.vr = checked_vr(vr, where);
      if (!vrs.insert(v.vr).second) throw std::runtime_error(where + ": value reference " + std::to_string(v.vr) +
                                                              " is declared twice");
      s.vars.push_back(v);
    } else if (key == "independent") {  // FMI 3: the time variable
      long long vr = -1;
      std::string name;
      if (!(ls >> vr >> name) || s.time_vr >= 0) throw std::runtime_error(where + ": a malformed independent line");
      const unsigned v = checked_vr(vr, where);
      if (!vrs3.insert(v).second) throw std::runtime_error(where + ": FMI 3 value reference " + std::to_string(v) +
                                                           " is declared twice");
      s.time_vr = v;
    } else if (key == "array" || key == "structural") {  // FMI 3 (their value references are FMI 3's own)
      long long vr = -1;
      if (key == "array") {
        PartSettings::Array a;
        long long first = -1;
        if (!(ls >> vr >> first >> a.count >> a.name) || a.count < 1 || a.count > (1 << 20))
          throw std::runtime_error(where + ": a malformed array line");
        a.vr = checked_vr(vr, where);
        a.first = checked_vr(first, where);
        if (!vrs3.insert(a.vr).second) throw std::runtime_error(where + ": FMI 3 value reference " +
                                                                  std::to_string(a.vr) + " is declared twice");
        s.arrays.push_back(a);
      } else {
        PartSettings::Structural d;
        if (!(ls >> vr >> d.name >> d.value) || !(d.value >= 1 && d.value <= 1e6 && d.value == std::floor(d.value)))
          throw std::runtime_error(where + ": a malformed structural line");
        d.vr = checked_vr(vr, where);
        if (!vrs3.insert(d.vr).second) throw std::runtime_error(where + ": FMI 3 value reference " +
                                                                  std::to_string(d.vr) + " is declared twice");
        s.structurals.push_back(d);
      }
    } else if (key == "param") {
      PartSettings::Param p;
      int integer = 0;
      long long vr = -1;
      if (!(ls >> vr >> integer >> p.start >> p.name >> p.key)) throw std::runtime_error(where + ": a malformed param line");
      p.vr = checked_vr(vr, where);
      if (!vrs.insert(p.vr).second) throw std::runtime_error(where + ": value reference " + std::to_string(p.vr) +
                                                              " is declared twice");
      p.integer = integer != 0;
      p.index = 0;
      const auto br = p.name.find('[');
      if (br != std::string::npos) {
        char* end = nullptr;
        const long j = std::strtol(p.name.c_str() + br + 1, &end, 10);
        if (!(end && *end == ']' && j >= 1 && j <= 64)) throw std::runtime_error(where + ": a malformed parameter name");
        p.index = int(j - 1);
      }
      s.params.push_back(p);
    } else {
      std::vector<double> v;
      std::string tok;
      while (ls >> tok) {
        char* end = nullptr;
        const double x = std::strtod(tok.c_str(), &end);
        if (end == tok.c_str() || *end != '\0') throw std::runtime_error(where + ": '" + tok + "' is not a number");
        v.push_back(x);
      }
      if (!s.values.emplace(key, std::move(v)).second) throw std::runtime_error(where + ": '" + key + "' repeats");
    }
  }
  if (s.num("format") != kSettingsFormat)
    throw std::runtime_error(path + " has settings format " + precise(s.num("format")) + ", this FMU reads " +
                             std::to_string(kSettingsFormat));
  return s;
}

noisesel::EngineConfig read_engine_config(const std::string& path) {
  noisesel::EngineConfig c;
  const auto problems = noisesel::from_text(read_file(path, noisesel::kMaxTextBytes), c, "engine.txt");
  if (!problems.empty()) throw noisesel::ConfigError(problems);
  return c;
}

}  // namespace nsfmu
