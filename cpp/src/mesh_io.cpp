#include "rigidseg/mesh_io.hpp"

#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/PolyMesh_ArrayKernelT.hh>

#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <system_error>
#include <vector>

namespace rigidseg {

MeshReadError::MeshReadError(const std::string& path, const std::string& location, const std::string& reason)
    : std::runtime_error(path + ": " + (location.empty() ? "" : location + ": ") + reason),
      path_(path),
      location_(location),
      reason_(reason) {}

namespace {

// ------------------------------------------------------------------ text helpers
// Bytes outside printable ASCII become \xNN: messages stay one line and decode anywhere.
std::string quote(std::string_view s, size_t max_chars = 60) {
  std::string out = "'";
  size_t n = 0;
  for (unsigned char c : s) {
    if (n++ == max_chars) {
      out += "...";
      break;
    }
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    }
  }
  return out + "'";
}

inline bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }

inline const char* skip_space(const char* p, const char* e) {
  while (p < e && is_space(*p)) ++p;
  return p;
}

inline const char* token_end(const char* p, const char* e) {
  while (p < e && !is_space(*p)) ++p;
  return p;
}

// The lines of a buffer, numbered from 1, without their '\n' and trailing '\r'.
class Lines {
 public:
  Lines(const char* begin, const char* end) : p_(begin), end_(end) {}
  bool next(std::string_view& line) {
    if (p_ >= end_) return false;
    const char* eol = static_cast<const char*>(std::memchr(p_, '\n', static_cast<size_t>(end_ - p_)));
    const char* stop = eol ? eol : end_;
    const char* e = stop;
    if (e > p_ && e[-1] == '\r') --e;
    line = std::string_view(p_, static_cast<size_t>(e - p_));
    p_ = eol ? eol + 1 : end_;
    ++number_;
    return true;
  }
  size_t number() const { return number_; }
  const char* position() const { return p_; }

 private:
  const char* p_;
  const char* end_;
  size_t number_ = 0;
};

enum class Parsed { ok, not_number, not_finite };

// A float64 from the token at p (which must end at whitespace or e); p moves past it.
Parsed parse_double(const char*& p, const char* e, double& out) {
  const char* s = p;
  if (s < e && *s == '+' && s + 1 < e && s[1] != '-') ++s;
  auto r = std::from_chars(s, e, out, std::chars_format::general);
  if (r.ec == std::errc::invalid_argument || (r.ptr < e && !is_space(*r.ptr))) return Parsed::not_number;
  if (r.ec == std::errc::result_out_of_range) {
    // beyond float64: an overflow is an error; an underflow (a negative exponent, or only
    // zeros before the point) rounds to zero, as strtod would
    const std::string_view token(s, static_cast<size_t>(r.ptr - s));
    const size_t exp = token.find_first_of("eE");
    const bool negative = !token.empty() && token[0] == '-';
    const std::string_view digits = token.substr(negative ? 1 : 0, exp == std::string_view::npos ? token.npos : exp);
    const bool underflow = exp != std::string_view::npos
                               ? exp + 1 < token.size() && token[exp + 1] == '-'
                               : digits.substr(0, digits.find('.')).find_first_not_of('0') == std::string_view::npos;
    out = underflow ? (negative ? -0.0 : 0.0) : std::numeric_limits<double>::infinity();
  }
  if (!std::isfinite(out)) return Parsed::not_finite;
  p = r.ptr;
  return Parsed::ok;
}

// An integer starting at p; returns the end of its digits, or nullptr if there is none.
const char* parse_integer(const char* p, const char* e, long long& out) {
  if (p < e && *p == '+' && p + 1 < e && p[1] != '-') ++p;
  auto r = std::from_chars(p, e, out);
  if (r.ec != std::errc()) return nullptr;
  return r.ptr;
}

std::string line_at(size_t n) { return "line " + std::to_string(n); }

// ------------------------------------------------------------------ mesh builder
// Collects vertices and fan-triangulated faces; checks each face's own indices.
struct Builder {
  std::vector<double> xyz;
  std::vector<Index> triangles;
  std::vector<Index> sorted;  // scratch for the repeated-index test of large polygons

  Index num_vertices() const { return static_cast<Index>(xyz.size() / 3); }

  // Empty when the face is accepted, else why not.
  std::string add_face(const std::vector<Index>& ids) {
    const size_t n = ids.size();
    if (n < 3) {
      return "a face needs at least 3 vertices, this one has " + std::to_string(n);
    }
    if (n <= 32) {
      for (size_t i = 0; i < n; ++i)
        for (size_t j = i + 1; j < n; ++j)
          if (ids[i] == ids[j]) return "the face repeats vertex index " + std::to_string(ids[i]);
    } else {
      sorted.assign(ids.begin(), ids.end());
      std::sort(sorted.begin(), sorted.end());
      auto it = std::adjacent_find(sorted.begin(), sorted.end());
      if (it != sorted.end()) return "the face repeats vertex index " + std::to_string(*it);
    }
    for (size_t i = 1; i + 1 < n; ++i) {
      triangles.push_back(ids[0]);
      triangles.push_back(ids[i]);
      triangles.push_back(ids[i + 1]);
    }
    return {};
  }

  MeshArrays finish() const {
    MeshArrays out;
    const Index nv = num_vertices();
    const Index nt = static_cast<Index>(triangles.size() / 3);
    out.vertices = Eigen::Map<const RowMatrixX3d>(xyz.data(), nv, 3);
    out.faces = Eigen::Map<const RowMatrixX3i>(triangles.data(), nt, 3);
    return out;
  }
};

// The largest face index seen, and where (a line or record number), for the range test
// once every vertex is known.
struct MaxIndex {
  long long value = -1;  // as written in the file
  Index index = -1;      // 0-based
  unsigned long long where = 0;
  void see(long long written, Index zero_based, unsigned long long at) {
    if (zero_based > index) {
      index = zero_based;
      value = written;
      where = at;
    }
  }
};

class Reader {
 public:
  Reader(std::string_view data, const std::string& name) : data_(data), name_(name) {}

 protected:
  [[noreturn]] void fail(const std::string& location, const std::string& reason) const {
    throw MeshReadError(name_, location, reason);
  }
  // The float64 at p (p is advanced past it); anything else is an error naming the token as `what`.
  double number(const char*& p, const char* e, const std::string& location, const char* what) const {
    const char* t = p;
    double value = 0;
    const Parsed r = parse_double(p, e, value);
    if (r != Parsed::ok) {
      fail(location, std::string(what) + " " + quote(std::string_view(t, static_cast<size_t>(token_end(t, e) - t))) +
                         (r == Parsed::not_number ? " is not a number" : " is not a finite float64 number"));
    }
    return value;
  }
  // kind names what MaxIndex::where counts: "line", or a binary PLY's element name
  void check_range(const MaxIndex& m, Index num_vertices, const char* base, const std::string& kind) const {
    if (m.index >= num_vertices) {
      fail(kind + " " + std::to_string(m.where), "face index " + std::to_string(m.value) + " is out of range: the file has " +
                        std::to_string(num_vertices) + " vertices (indices start at " + base + ")");
    }
  }
  void check_not_empty(const Builder& b) const {
    if (b.num_vertices() == 0) fail("", "the file holds no vertices");
  }
  std::string_view data_;
  const std::string& name_;
};

// ------------------------------------------------------------------ OBJ
bool obj_statement_ignored(std::string_view key) {
  // Statements of the OBJ specification that carry no vertex or face of the mesh.
  static const char* const ignored[] = {
      "vt", "vn", "vp", "l", "p", "g", "o", "s", "mg", "usemtl", "mtllib", "usemap", "maplib",
      "lod", "bevel", "c_interp", "d_interp", "shadow_obj", "trace_obj", "ctech", "stech",
      "cstype", "deg", "bmat", "step", "curv", "curv2", "surf", "parm", "trim", "hole", "scrv",
      "sp", "end", "con", "call", "csh", "res"};
  for (const char* k : ignored)
    if (key == k) return true;
  return false;
}

class ObjReader : Reader {
 public:
  using Reader::Reader;
  MeshArrays read() {
    Builder b;
    MaxIndex max_index;
    std::vector<Index> ids;
    Lines lines(data_.data(), data_.data() + data_.size());
    std::string_view line;
    while (lines.next(line)) {
      const char* p = skip_space(line.data(), line.data() + line.size());
      const char* e = line.data() + line.size();
      if (p == e || *p == '#') continue;
      const char* k = p;
      p = token_end(p, e);
      const std::string_view key(k, static_cast<size_t>(p - k));
      if (key == "v") {
        for (int c = 0; c < 3; ++c) {
          p = skip_space(p, e);
          if (p == e) {
            fail(line_at(lines.number()), "a vertex needs 3 coordinates, this one has " + std::to_string(c) +
                                              ": " + quote(line));
          }
          b.xyz.push_back(number(p, e, line_at(lines.number()), "coordinate"));
        }
      } else if (key == "f") {
        ids.clear();
        const Index known = b.num_vertices();
        for (;;) {
          p = skip_space(p, e);
          if (p == e || *p == '#') break;
          const char* t = p;
          const char* te = token_end(p, e);
          long long v = 0;
          const char* q = parse_integer(t, te, v);
          if (!q || (q != te && *q != '/')) {
            fail(line_at(lines.number()), "face vertex " + quote(std::string_view(t, te - t)) +
                                              " is not a vertex index");
          }
          Index id;
          if (v == 0) {
            fail(line_at(lines.number()), "face index 0: OBJ indices start at 1 (negative ones count back)");
          } else if (v < 0) {
            if (-v > known) {
              fail(line_at(lines.number()), "relative face index " + std::to_string(v) +
                                                " reaches before the first vertex (" + std::to_string(known) +
                                                " vertices so far)");
            }
            id = known + v;
          } else {
            id = v - 1;
            if (id >= known) max_index.see(v, id, lines.number());
          }
          ids.push_back(id);
          p = te;
        }
        const std::string problem = b.add_face(ids);
        if (!problem.empty()) fail(line_at(lines.number()), problem + ": " + quote(line));
      } else if (!obj_statement_ignored(key)) {
        fail(line_at(lines.number()), "unknown OBJ statement " + quote(key) + ": " + quote(line));
      }
    }
    check_not_empty(b);
    check_range(max_index, b.num_vertices(), "1", "line");
    return b.finish();
  }
};

// ------------------------------------------------------------------ OFF
class OffReader : Reader {
 public:
  using Reader::Reader;
  MeshArrays read() {
    const char* end = data_.data() + data_.size();
    Lines lines(data_.data(), end);
    std::string_view line;
    const char *p = nullptr, *e = nullptr;
    // the next line holding data (comments and blank lines skipped)
    auto next = [&]() -> bool {
      while (lines.next(line)) {
        p = skip_space(line.data(), line.data() + line.size());
        e = line.data() + line.size();
        const char* hash = static_cast<const char*>(std::memchr(p, '#', static_cast<size_t>(e - p)));
        if (hash) e = hash;
        while (e > p && is_space(e[-1])) --e;
        if (p < e) return true;
      }
      return false;
    };
    if (!next()) fail("", "the file is empty");
    // header keyword: [ST][C][N][4][n]OFF; the counts may follow on the same line
    {
      const char* t = p;
      const char* te = token_end(p, e);
      const std::string_view key(t, static_cast<size_t>(te - t));
      if (key.size() >= 3 && key.substr(key.size() - 3) == "OFF") {
        const std::string_view flags = key.substr(0, key.size() - 3);
        if (flags.find('4') != std::string_view::npos || flags.find('n') != std::string_view::npos) {
          fail(line_at(lines.number()), "OFF files of other than 3 dimensions (" + quote(key) + ") are not supported");
        }
        for (char c : flags) {
          if (c != 'S' && c != 'T' && c != 'C' && c != 'N') fail(line_at(lines.number()), "unknown OFF header " + quote(key));
        }
        p = skip_space(te, e);
        if (p < e && std::string_view(p, static_cast<size_t>(token_end(p, e) - p)) == "BINARY") {
          fail(line_at(lines.number()), "binary OFF is not supported (write it as ascii OFF, OBJ or PLY)");
        }
        if (p == e && !next()) fail("", "the file ends after its OFF header: no vertex and face counts");
      } else if (key.find("OFF") != std::string_view::npos || !(std::isdigit(static_cast<unsigned char>(key[0])) || key[0] == '+')) {
        fail(line_at(lines.number()), "not an OFF file: the first line is " + quote(line));
      }
    }
    long long counts[3] = {0, 0, 0};
    const size_t counts_line = lines.number();
    for (int i = 0; i < 3; ++i) {
      p = skip_space(p, e);
      if (p == e) {
        if (i == 2) break;  // the edge count is optional
        fail(line_at(counts_line), "the OFF header needs the vertex and face counts: " + quote(line));
      }
      const char* te = token_end(p, e);
      const char* q = parse_integer(p, te, counts[i]);
      if (!q || q != te || counts[i] < 0) {
        fail(line_at(counts_line), "the OFF counts must be non-negative integers: " + quote(line));
      }
      p = te;
    }
    if (skip_space(p, e) != e) fail(line_at(counts_line), "more than 3 counts in the OFF header: " + quote(line));
    const long long nv = counts[0], nf = counts[1];
    if (nv == 0) fail(line_at(counts_line), "the header declares no vertices");
    // every vertex is at least "0 0 0\n" and every face "3 0 1 2\n": check before allocating
    const unsigned long long left = static_cast<unsigned long long>(end - lines.position());
    const unsigned long long need_v = 6ULL, need_f = 8ULL;
    if (static_cast<unsigned long long>(nv) > (left + 1) / need_v ||
        static_cast<unsigned long long>(nf) > (left + 1 - need_v * nv) / need_f) {
      fail(line_at(counts_line), "the header declares " + std::to_string(nv) + " vertices and " +
                                     std::to_string(nf) + " faces, more than the " + std::to_string(left) +
                                     " bytes after it can hold");
    }
    Builder b;
    b.xyz.reserve(static_cast<size_t>(3 * nv));
    b.triangles.reserve(static_cast<size_t>(3 * nf));
    for (long long i = 0; i < nv; ++i) {
      if (!next()) {
        fail("", "the header declares " + std::to_string(nv) + " vertices, the file holds " + std::to_string(i));
      }
      for (int c = 0; c < 3; ++c) {
        p = skip_space(p, e);
        if (p == e) {
          fail(line_at(lines.number()), "vertex " + std::to_string(i) + " needs 3 coordinates: " + quote(line));
        }
        b.xyz.push_back(number(p, e, line_at(lines.number()), "coordinate"));
      }
    }
    std::vector<Index> ids;
    for (long long i = 0; i < nf; ++i) {
      if (!next()) {
        fail("", "the header declares " + std::to_string(nf) + " faces, the file holds " + std::to_string(i));
      }
      const char* te = token_end(p, e);
      long long n = 0;
      const char* q = parse_integer(p, te, n);
      if (!q || q != te || n < 0) {
        fail(line_at(lines.number()), "expected a face (count, then vertex indices), found " + quote(line) +
                                          " (does the header declare too few vertices?)");
      }
      p = te;
      ids.clear();
      for (long long j = 0; j < n; ++j) {
        p = skip_space(p, e);
        if (p == e) {
          fail(line_at(lines.number()), "the face lists " + std::to_string(n) + " vertices but holds " +
                                            std::to_string(j) + ": " + quote(line));
        }
        const char* t = p;
        const char* tend = token_end(p, e);
        long long v = 0;
        const char* r = parse_integer(t, tend, v);
        if (!r || r != tend) {
          fail(line_at(lines.number()), "face vertex " + quote(std::string_view(t, tend - t)) + " is not a vertex index");
        }
        if (v < 0 || v >= nv) {
          fail(line_at(lines.number()), "face index " + std::to_string(v) + " is out of range: the file has " +
                                            std::to_string(nv) + " vertices (indices start at 0)");
        }
        ids.push_back(static_cast<Index>(v));
        p = tend;
      }
      const std::string problem = b.add_face(ids);  // what follows the indices (a colour) is ignored
      if (!problem.empty()) fail(line_at(lines.number()), problem + ": " + quote(line));
    }
    if (next()) {
      fail(line_at(lines.number()), "data after the " + std::to_string(nf) +
                                        " faces the header declares (does it declare too few?): " + quote(line));
    }
    return b.finish();
  }
};

// ------------------------------------------------------------------ PLY
enum class PlyType { i8, u8, i16, u16, i32, u32, f32, f64 };

bool ply_type(std::string_view s, PlyType& t) {
  static const std::pair<const char*, PlyType> names[] = {
      {"char", PlyType::i8},    {"int8", PlyType::i8},     {"uchar", PlyType::u8},   {"uint8", PlyType::u8},
      {"short", PlyType::i16},  {"int16", PlyType::i16},   {"ushort", PlyType::u16}, {"uint16", PlyType::u16},
      {"int", PlyType::i32},    {"int32", PlyType::i32},   {"uint", PlyType::u32},   {"uint32", PlyType::u32},
      {"float", PlyType::f32},  {"float32", PlyType::f32}, {"double", PlyType::f64}, {"float64", PlyType::f64}};
  for (const auto& n : names) {
    if (s == n.first) {
      t = n.second;
      return true;
    }
  }
  return false;
}

size_t ply_size(PlyType t) {
  switch (t) {
    case PlyType::i8: case PlyType::u8: return 1;
    case PlyType::i16: case PlyType::u16: return 2;
    case PlyType::i32: case PlyType::u32: case PlyType::f32: return 4;
    case PlyType::f64: return 8;
  }
  return 0;
}

bool ply_integer(PlyType t) { return t != PlyType::f32 && t != PlyType::f64; }

struct PlyProperty {
  std::string name;
  bool list = false;
  PlyType type = PlyType::f32;        // the value type (of the items, for a list)
  PlyType count_type = PlyType::u8;   // lists only
};

struct PlyElement {
  std::string name;
  unsigned long long count = 0;
  std::vector<PlyProperty> props;
  size_t line = 0;
};

template <typename T>
inline T load(const unsigned char* p, bool swap) {
  unsigned char b[sizeof(T)];
  std::memcpy(b, p, sizeof(T));
  if (swap) std::reverse(b, b + sizeof(T));
  T v;
  std::memcpy(&v, b, sizeof(T));
  return v;
}

inline double load_double(const unsigned char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::i8: return static_cast<double>(static_cast<std::int8_t>(*p));
    case PlyType::u8: return static_cast<double>(*p);
    case PlyType::i16: return load<std::int16_t>(p, swap);
    case PlyType::u16: return load<std::uint16_t>(p, swap);
    case PlyType::i32: return load<std::int32_t>(p, swap);
    case PlyType::u32: return load<std::uint32_t>(p, swap);
    case PlyType::f32: return static_cast<double>(load<float>(p, swap));
    case PlyType::f64: return load<double>(p, swap);
  }
  return 0;
}

inline long long load_integer(const unsigned char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::i8: return static_cast<std::int8_t>(*p);
    case PlyType::u8: return *p;
    case PlyType::i16: return load<std::int16_t>(p, swap);
    case PlyType::u16: return load<std::uint16_t>(p, swap);
    case PlyType::i32: return load<std::int32_t>(p, swap);
    case PlyType::u32: return load<std::uint32_t>(p, swap);
    default: return 0;  // float index types are refused with the header
  }
}

class PlyReader : Reader {
 public:
  using Reader::Reader;
  MeshArrays read() {
    parse_header();
    check_sizes();
    Builder b;
    b.xyz.reserve(static_cast<size_t>(3 * elements_[vertex_].count));
    if (face_ >= 0) b.triangles.reserve(static_cast<size_t>(3 * elements_[face_].count));
    if (ascii_) {
      read_ascii(b);
    } else {
      read_binary(b);
    }
    check_not_empty(b);
    check_range(max_index_, b.num_vertices(), "0", ascii_ ? "line" : "face");
    return b.finish();
  }

 private:
  void parse_header() {
    const char* end = data_.data() + data_.size();
    Lines lines(data_.data(), end);
    std::string_view line;
    if (!lines.next(line) || std::string_view(line.data(), static_cast<size_t>(token_end(line.data(), line.data() + line.size()) - line.data())) != "ply" ||
        skip_space(line.data() + 3, line.data() + line.size()) != line.data() + line.size()) {
      fail("line 1", "not a PLY file (the first line is not 'ply')");
    }
    bool have_format = false;
    for (;;) {
      if (!lines.next(line)) fail("", "the PLY header has no end_header line");
      const char* p = skip_space(line.data(), line.data() + line.size());
      const char* e = line.data() + line.size();
      std::vector<std::string_view> words;
      while (p < e) {
        const char* t = token_end(p, e);
        words.emplace_back(p, static_cast<size_t>(t - p));
        p = skip_space(t, e);
      }
      const std::string where = line_at(lines.number());
      if (words.empty()) continue;
      const std::string_view key = words[0];
      if (key == "end_header") break;
      if (key == "comment" || key == "obj_info") continue;
      if (key == "format") {
        if (words.size() < 2) fail(where, "the format line names no format: " + quote(line));
        if (words[1] == "ascii") {
          ascii_ = true;
        } else if (words[1] == "binary_little_endian" || words[1] == "binary_big_endian") {
          ascii_ = false;
          big_endian_ = words[1] == "binary_big_endian";
        } else {
          fail(where, "unknown PLY format " + quote(words[1]));
        }
        have_format = true;
      } else if (key == "element") {
        unsigned long long count = 0;
        if (words.size() != 3) fail(where, "an element line is 'element NAME COUNT': " + quote(line));
        auto r = std::from_chars(words[2].data(), words[2].data() + words[2].size(), count);
        if (r.ec != std::errc() || r.ptr != words[2].data() + words[2].size()) {
          fail(where, "the element count " + quote(words[2]) + " is not a non-negative integer");
        }
        PlyElement el;
        el.name = std::string(words[1]);
        el.count = count;
        el.line = lines.number();
        for (const auto& other : elements_)
          if (other.name == el.name) fail(where, "a second element named " + quote(words[1]));
        elements_.push_back(std::move(el));
      } else if (key == "property") {
        if (elements_.empty()) fail(where, "a property before any element: " + quote(line));
        PlyProperty prop;
        if (words.size() == 5 && words[1] == "list") {
          prop.list = true;
          if (!ply_type(words[2], prop.count_type) || !ply_integer(prop.count_type)) {
            fail(where, "a list's count type must be an integer type, not " + quote(words[2]));
          }
          if (!ply_type(words[3], prop.type)) fail(where, "unknown property type " + quote(words[3]));
          prop.name = std::string(words[4]);
        } else if (words.size() == 3) {
          if (!ply_type(words[1], prop.type)) fail(where, "unknown property type " + quote(words[1]));
          prop.name = std::string(words[2]);
        } else {
          fail(where, "a property line is 'property TYPE NAME' or 'property list COUNT_TYPE TYPE NAME': " +
                          quote(line));
        }
        elements_.back().props.push_back(std::move(prop));
      } else {
        fail(where, "unknown PLY header line " + quote(line));
      }
    }
    if (!have_format) fail("", "the PLY header has no format line");
    body_ = lines.position();
    body_line_ = lines.number();
    for (size_t i = 0; i < elements_.size(); ++i) {
      if (elements_[i].name == "vertex") vertex_ = static_cast<int>(i);
      if (elements_[i].name == "face") face_ = static_cast<int>(i);
    }
    if (vertex_ < 0) fail("", "the PLY header declares no vertex element");
    const PlyElement& ve = elements_[vertex_];
    const char* axes[3] = {"x", "y", "z"};
    for (int c = 0; c < 3; ++c) {
      for (size_t j = 0; j < ve.props.size(); ++j)
        if (ve.props[j].name == axes[c]) xyz_[c] = static_cast<int>(j);
      if (xyz_[c] < 0 || ve.props[xyz_[c]].list) {
        fail(line_at(ve.line), std::string("the vertex element has no scalar property ") + axes[c]);
      }
    }
    if (face_ >= 0) {
      const PlyElement& fe = elements_[face_];
      for (size_t j = 0; j < fe.props.size(); ++j)
        if (fe.props[j].list && (fe.props[j].name == "vertex_indices" || fe.props[j].name == "vertex_index"))
          indices_ = static_cast<int>(j);
      if (indices_ < 0 && fe.count > 0) fail(line_at(fe.line), "the face element has no vertex_indices list");
      if (indices_ >= 0 && !ply_integer(fe.props[indices_].type)) {
        fail(line_at(fe.line), "the face vertex indices must be of an integer type");
      }
    }
  }

  // Each declared record takes some bytes: refuse counts the file cannot hold before
  // anything is allocated (or iterated over).
  void check_sizes() const {
    const unsigned long long left = static_cast<unsigned long long>(data_.data() + data_.size() - body_);
    unsigned long long used = 0;
    for (const auto& el : elements_) {
      unsigned long long least = 0;  // bytes of one record, at the least
      for (const auto& p : el.props) least += ascii_ ? 2 : (p.list ? ply_size(p.count_type) : ply_size(p.type));
      if (least == 0) {
        if (el.count > 0 && &el == &elements_[vertex_]) fail(line_at(el.line), "the vertex element has no properties");
        continue;
      }
      if (el.count > (left + 1 - std::min(used, left + 1)) / least) {
        fail(line_at(el.line), "the header declares " + std::to_string(el.count) + " " + el.name +
                                   " records, more than the " + std::to_string(left) +
                                   " bytes after the header can hold");
      }
      used += el.count * least;
    }
  }

  std::string record(const PlyElement& el, unsigned long long i) const {
    return el.name + " " + std::to_string(i);
  }

  void read_binary(Builder& b) {
    const auto* p = reinterpret_cast<const unsigned char*>(body_);
    const auto* end = reinterpret_cast<const unsigned char*>(data_.data() + data_.size());
    const bool swap = big_endian_ != native_big_endian();
    std::vector<Index> ids;
    for (size_t ei = 0; ei < elements_.size(); ++ei) {
      const PlyElement& el = elements_[ei];
      bool fixed = true;
      size_t stride = 0;
      for (const auto& prop : el.props) {
        fixed = fixed && !prop.list;
        stride += prop.list ? 0 : ply_size(prop.type);
      }
      if (fixed) {
        // records of one size: the size check guarantees count * stride bytes
        if (stride == 0) continue;
        if (el.count > static_cast<unsigned long long>(end - p) / stride) {
          fail("", "truncated: the " + el.name + " records reach past the end of the file");
        }
        if (static_cast<int>(ei) == vertex_) {
          size_t offset[3] = {0, 0, 0};
          for (int c = 0; c < 3; ++c)
            for (int j = 0; j < xyz_[c]; ++j) offset[c] += ply_size(el.props[j].type);
          const PlyType t[3] = {el.props[xyz_[0]].type, el.props[xyz_[1]].type, el.props[xyz_[2]].type};
          for (unsigned long long i = 0; i < el.count; ++i, p += stride) {
            for (int c = 0; c < 3; ++c) {
              const double v = load_double(p + offset[c], t[c], swap);
              if (!std::isfinite(v)) {
                fail(record(el, i), std::string("coordinate ") + "xyz"[c] + " is not a finite number");
              }
              b.xyz.push_back(v);
            }
          }
        } else {
          p += el.count * stride;
        }
        continue;
      }
      const bool is_face = static_cast<int>(ei) == face_;
      for (unsigned long long i = 0; i < el.count; ++i) {
        for (size_t j = 0; j < el.props.size(); ++j) {
          const PlyProperty& prop = el.props[j];
          if (!prop.list) {
            const size_t s = ply_size(prop.type);
            if (static_cast<size_t>(end - p) < s) fail(record(el, i), "truncated: the record reaches past the end of the file");
            if (static_cast<int>(ei) == vertex_) {
              for (int c = 0; c < 3; ++c) {
                if (xyz_[c] == static_cast<int>(j)) {
                  const double v = load_double(p, prop.type, swap);
                  if (!std::isfinite(v)) fail(record(el, i), std::string("coordinate ") + "xyz"[c] + " is not a finite number");
                  coords_[c] = v;
                }
              }
            }
            p += s;
            continue;
          }
          const size_t cs = ply_size(prop.count_type);
          if (static_cast<size_t>(end - p) < cs) fail(record(el, i), "truncated: the record reaches past the end of the file");
          const long long n = load_integer(p, prop.count_type, swap);
          p += cs;
          const size_t s = ply_size(prop.type);
          if (n < 0 || static_cast<unsigned long long>(n) > static_cast<unsigned long long>(end - p) / s) {
            fail(record(el, i), "truncated or corrupt: a list of " + std::to_string(n) +
                                    " items reaches past the end of the file");
          }
          if (is_face && static_cast<int>(j) == indices_) {
            ids.clear();
            for (long long k = 0; k < n; ++k, p += s) {
              const long long v = load_integer(p, prop.type, swap);
              if (v < 0) fail(record(el, i), "negative face index " + std::to_string(v));
              max_index_.see(v, static_cast<Index>(v), i);
              ids.push_back(static_cast<Index>(v));
            }
            const std::string problem = b.add_face(ids);
            if (!problem.empty()) fail(record(el, i), problem);
          } else {
            p += static_cast<size_t>(n) * s;
          }
        }
        if (static_cast<int>(ei) == vertex_) b.xyz.insert(b.xyz.end(), coords_, coords_ + 3);
      }
    }
    if (p != end) {
      fail("", std::to_string(end - p) + " bytes after the last record the header declares "
                                         "(does it declare too few faces?)");
    }
  }

  void read_ascii(Builder& b) {
    const char* end = data_.data() + data_.size();
    Lines lines(body_, end);
    std::string_view line;
    const char *p = nullptr, *e = nullptr;
    auto next = [&]() -> bool {
      while (lines.next(line)) {
        p = skip_space(line.data(), line.data() + line.size());
        e = line.data() + line.size();
        if (p < e) return true;
      }
      return false;
    };
    auto where = [&]() { return line_at(body_line_ + lines.number()); };
    std::vector<Index> ids;
    for (size_t ei = 0; ei < elements_.size(); ++ei) {
      const PlyElement& el = elements_[ei];
      if (el.props.empty()) continue;
      const bool is_vertex = static_cast<int>(ei) == vertex_, is_face = static_cast<int>(ei) == face_;
      for (unsigned long long i = 0; i < el.count; ++i) {
        if (!next()) {
          fail("", "the header declares " + std::to_string(el.count) + " " + el.name + " records, the file holds " +
                       std::to_string(i));
        }
        for (size_t j = 0; j < el.props.size(); ++j) {
          const PlyProperty& prop = el.props[j];
          long long n = 1;
          if (prop.list) {
            p = skip_space(p, e);
            const char* te = token_end(p, e);
            const char* q = p < e ? parse_integer(p, te, n) : nullptr;
            if (!q || q != te || n < 0) {
              fail(where(), "expected a list count for " + quote(prop.name) + ", found " + quote(line));
            }
            p = te;
            if (is_face && static_cast<int>(j) == indices_) ids.clear();
          }
          for (long long k = 0; k < n; ++k) {
            p = skip_space(p, e);
            if (p == e) {
              fail(where(), "the " + el.name + " record has fewer values than its properties: " + quote(line));
            }
            const char* t = p;
            const char* te = token_end(p, e);
            if (ply_integer(prop.type)) {
              long long v = 0;
              const char* q = parse_integer(t, te, v);
              if (!q || q != te) fail(where(), quote(std::string_view(t, te - t)) + " is not an integer");
              if (is_face && prop.list && static_cast<int>(j) == indices_) {
                if (v < 0) fail(where(), "negative face index " + std::to_string(v));
                max_index_.see(v, static_cast<Index>(v), body_line_ + lines.number());
                ids.push_back(static_cast<Index>(v));
              } else if (is_vertex) {
                for (int c = 0; c < 3; ++c)
                  if (xyz_[c] == static_cast<int>(j)) coords_[c] = static_cast<double>(v);
              }
              p = te;
            } else {
              const double v = number(p, e, where(), "value");
              if (is_vertex && !prop.list)
                for (int c = 0; c < 3; ++c)
                  if (xyz_[c] == static_cast<int>(j)) coords_[c] = v;
            }
          }
          if (is_face && prop.list && static_cast<int>(j) == indices_) {
            const std::string problem = b.add_face(ids);
            if (!problem.empty()) fail(where(), problem + ": " + quote(line));
          }
        }
        if (skip_space(p, e) != e) {
          fail(where(), "the " + el.name + " record has more values than its properties (does the header "
                        "declare too few " + (is_face ? std::string("faces") : el.name + " records") + "?): " + quote(line));
        }
        if (is_vertex) b.xyz.insert(b.xyz.end(), coords_, coords_ + 3);
      }
    }
    if (next()) fail(where(), "data after the last record the header declares: " + quote(line));
  }

  static bool native_big_endian() {
    const std::uint16_t one = 1;
    unsigned char b;
    std::memcpy(&b, &one, 1);
    return b == 0;
  }

  std::vector<PlyElement> elements_;
  bool ascii_ = true, big_endian_ = false;
  const char* body_ = nullptr;
  size_t body_line_ = 0;
  int vertex_ = -1, face_ = -1, indices_ = -1;
  int xyz_[3] = {-1, -1, -1};
  double coords_[3] = {0, 0, 0};
  MaxIndex max_index_;
};

// ------------------------------------------------------------------ files
std::string lower_extension(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  const size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

std::string read_file(const std::string& path) {
  auto why = [](int err) { return std::error_code(err, std::generic_category()).message(); };
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) throw MeshReadError(path, "", "cannot open the file: " + why(errno));
  struct stat st;
  if (fstat(fileno(f.get()), &st) != 0) throw MeshReadError(path, "", "cannot read the file: " + why(errno));
  if (!S_ISREG(st.st_mode)) throw MeshReadError(path, "", "not a regular file");
  std::string data(static_cast<size_t>(st.st_size), '\0');
  if (!data.empty() && std::fread(&data[0], 1, data.size(), f.get()) != data.size()) {
    throw MeshReadError(path, "", "cannot read the file: " + why(errno ? errno : EIO));
  }
  return data;
}

struct Traits : OpenMesh::DefaultTraits {
  typedef OpenMesh::Vec3d Point;
};
// A polygon mesh keeps every face of the file (a TriMesh would drop the polygons it
// cannot add); the arrays are triangulated here.
using PolyMesh = OpenMesh::PolyMesh_ArrayKernelT<Traits>;

void silence_openmesh_once() {
  static std::once_flag flag;
  // OpenMesh prints warnings (e.g. complex edges) to its own stream; rigidseg reports
  // problems through exceptions instead.
  std::call_once(flag, [] { omerr().disable(); omlog().disable(); });
}

}  // namespace

MeshArrays parse_mesh(std::string_view data, MeshFormat format, const std::string& name) {
  switch (format) {
    case MeshFormat::obj: return ObjReader(data, name).read();
    case MeshFormat::off: return OffReader(data, name).read();
    case MeshFormat::ply: return PlyReader(data, name).read();
  }
  throw MeshReadError(name, "", "unknown mesh format");
}

MeshArrays read_mesh(const std::string& path) {
  const std::string ext = lower_extension(path);
  MeshFormat format;
  if (ext == ".obj") {
    format = MeshFormat::obj;
  } else if (ext == ".off") {
    format = MeshFormat::off;
  } else if (ext == ".ply") {
    format = MeshFormat::ply;
  } else {
    return read_mesh_openmesh(path);
  }
  const std::string data = read_file(path);
  return parse_mesh(data, format, path);
}

MeshArrays read_mesh_openmesh(const std::string& path) {
  silence_openmesh_once();
  PolyMesh mesh;
  OpenMesh::IO::Options options;
  if (!OpenMesh::IO::read_mesh(mesh, path, options)) {
    throw MeshReadError(path, "", "OpenMesh could not read this file (missing, unreadable, "
                                  "unsupported extension or malformed content)");
  }
  if (mesh.n_vertices() == 0) throw MeshReadError(path, "", "the file holds no vertices");
  MeshArrays out;
  out.vertices.resize(static_cast<Index>(mesh.n_vertices()), 3);
  for (auto vh : mesh.vertices()) {
    const auto& p = mesh.point(vh);
    out.vertices.row(vh.idx()) << p[0], p[1], p[2];
  }
  Index num_triangles = 0;
  for (auto fh : mesh.faces()) num_triangles += static_cast<Index>(mesh.valence(fh)) - 2;
  out.faces.resize(num_triangles, 3);
  Index t = 0;
  std::vector<int> ids;
  for (auto fh : mesh.faces()) {
    ids.clear();
    for (auto vh : mesh.fv_range(fh)) ids.push_back(vh.idx());
    for (size_t i = 1; i + 1 < ids.size(); ++i) out.faces.row(t++) << ids[0], ids[i], ids[i + 1];
  }
  return out;
}

}  // namespace rigidseg
