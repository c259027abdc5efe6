#include "rigidseg/register.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <memory>
#include <queue>
#include <stdexcept>
#include <string>
#include <utility>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "rigidseg/knn.hpp"
#include "rigidseg/mesh.hpp"
#include "rigidseg/rigid.hpp"

namespace rigidseg {

namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

/// Geodesic distances are integers in units of this fraction of the mean edge length, so
/// that the patch decisions (farthest vertex, nearest centre, radius) on meshes with
/// exactly tied path lengths (regular grids, mirrored parts) do not follow rounding errors.
constexpr double kGeodesicQuantumEdges = 1.0 / (1 << 20);
/// A vertex normal's weight is a^2 / (a^2 + tau^2), a its area-weighted length, tau this
/// fraction of the mean a over the vertices: normals on zero-area slivers are rounding noise.
constexpr double kNormalReliability = 1e-2;
/// vertex_normals: a vertex has no normal when its summed face normal is under this
/// fraction of its faces' summed edge products (the sine of a sliver's angle at rounding level).
constexpr double kDegenerateNormal = 1e-8;
/// A pair's weight ramps from 0 to 1 as its query's squared distances to its first and
/// second nearest points differ by 0 .. this many squared mean edge lengths of the
/// queried mesh, so that a nearest-neighbour switch at a near tie changes nothing.
constexpr double kTieGapEdgesSq = 0.1;

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return s;
}

void check_faces(const Eigen::Ref<const RowMatrixX3i>& faces, Index num_vertices, const char* what) {
  if (faces.size() == 0) return;
  if (faces.minCoeff() < 0 || faces.maxCoeff() >= num_vertices)
    throw std::invalid_argument(std::string(what) + " faces must hold indices in [0, " +
                                std::to_string(num_vertices) + ")");
}

double mean_edge_length(const Eigen::Ref<const RowMatrixX3d>& v, const Eigen::Ref<const RowMatrixX2i>& edges) {
  double sum = 0.0;
  for (Index e = 0; e < edges.rows(); ++e) sum += (v.row(edges(e, 0)) - v.row(edges(e, 1))).norm();
  return edges.rows() > 0 ? sum / static_cast<double>(edges.rows()) : 0.0;
}

struct MeshStats {
  double mean_edge = 0.0;
  double area = 0.0;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  ///< of the surface (of the points without faces)
  /// 2 sqrt(3) times the radius of gyration (of the surface, or of the points without
  /// faces): the diagonal of the box with the same second moments, which unlike the
  /// bounding box does not change when the model is rotated
  double moment_diagonal = 0.0;
};

MeshStats mesh_stats(const Eigen::Ref<const RowMatrixX3d>& v, const Eigen::Ref<const RowMatrixX3i>& f,
                     const RowMatrixX2i& edges) {
  MeshStats s;
  s.mean_edge = mean_edge_length(v, edges);
  const Eigen::Vector3d origin = v.rows() > 0 ? Eigen::Vector3d(v.row(0)) : Eigen::Vector3d::Zero();
  Eigen::Vector3d first = Eigen::Vector3d::Zero();
  double second = 0.0;
  for (Index i = 0; i < f.rows(); ++i) {
    const Eigen::Vector3d a = v.row(f(i, 0)).transpose() - origin, b = v.row(f(i, 1)).transpose() - origin,
                          c = v.row(f(i, 2)).transpose() - origin;
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const Eigen::Vector3d m = (a + b + c) / 3.0;
    s.area += area;
    first += area * m;
    // exact integral of |x|^2 over the triangle
    second += area * (m.squaredNorm() + ((a - m).squaredNorm() + (b - m).squaredNorm() + (c - m).squaredNorm()) / 12.0);
  }
  double mass = s.area;
  if (!(mass > 0.0)) {  // a point cloud: every vertex weighs the same
    first.setZero();
    second = 0.0;
    for (Index i = 0; i < v.rows(); ++i) {
      const Eigen::Vector3d x = v.row(i).transpose() - origin;
      first += x;
      second += x.squaredNorm();
    }
    mass = static_cast<double>(v.rows());
  }
  s.centroid = origin;
  if (mass > 0.0) {
    s.centroid += first / mass;
    const double r2 = second / mass - (first / mass).squaredNorm();
    s.moment_diagonal = 2.0 * std::sqrt(3.0 * std::max(r2, 0.0));
  }
  return s;
}

/// Unit vertex normals and their reliability in [0, 1] (see kNormalReliability).
struct Normals {
  RowMatrixX3d unit;               // [#V, 3], zero where undefined
  Eigen::VectorXd reliability;     // [#V]
};

Normals reliable_normals(const Eigen::Ref<const RowMatrixX3d>& vertices, const Eigen::Ref<const RowMatrixX3i>& faces) {
  Normals out;
  out.unit = RowMatrixX3d::Zero(vertices.rows(), 3);
  out.reliability = Eigen::VectorXd::Zero(vertices.rows());
  for (Index f = 0; f < faces.rows(); ++f) {
    const Eigen::Vector3d a = vertices.row(faces(f, 0)), b = vertices.row(faces(f, 1)),
                          c = vertices.row(faces(f, 2));
    const Eigen::Vector3d fn = (b - a).cross(c - a);  // twice the area times the unit normal
    for (int k = 0; k < 3; ++k) out.unit.row(faces(f, k)) += fn.transpose();
  }
  const Eigen::VectorXd len = out.unit.rowwise().norm();
  // the mean over every vertex (a sum of continuous terms), not over the vertices with a
  // nonzero normal, whose count jumps when a sliver's rounding error is exactly zero
  const double mean = len.size() > 0 ? len.sum() / static_cast<double>(len.size()) : 0.0;
  if (!(mean > 0.0)) return out;
  const double tau_sq = std::pow(kNormalReliability * mean, 2);
  for (Index v = 0; v < len.size(); ++v) {
    if (!(len[v] > 0.0)) continue;
    out.unit.row(v) /= len[v];
    out.reliability[v] = len[v] * len[v] / (len[v] * len[v] + tau_sq);
  }
  return out;
}

/// One level of the coarse-to-fine schedule: the patch structure on the source.
struct Level {
  double radius = 0.0;
  Index num_patches = 0;
  VectorXi patch;                                   // per vertex
  std::vector<std::vector<Index>> members;          // per patch
  std::vector<Eigen::Vector3d> centroid;            // rest centroid per patch
  std::vector<std::vector<Index>> neighbors;        // patch adjacency (sorted)
  std::vector<std::pair<Index, Index>> pairs;       // neighbouring pairs p < q
  std::vector<std::array<Eigen::Vector4d, 4>> virt; // per pair: virtual homogeneous points
  double rigidity_norm = 1.0;                       // sum over pairs of |P_p| + |P_q|
};

VectorXi geodesic_patches_adj(const Eigen::Ref<const RowMatrixX3d>& vertices, const Adjacency& adj,
                              double radius, double quantum, std::vector<Index>* centers_out);

Level build_level(const Eigen::Ref<const RowMatrixX3d>& x, const RowMatrixX2i& edges, const Adjacency& adj,
                  double radius, double quantum) {
  Level L;
  L.radius = radius;
  std::vector<Index> centers;
  L.patch = geodesic_patches_adj(x, adj, radius, quantum, &centers);
  const Index P = static_cast<Index>(centers.size());
  L.num_patches = P;
  L.members.assign(static_cast<size_t>(P), {});
  L.centroid.assign(static_cast<size_t>(P), Eigen::Vector3d::Zero());
  std::vector<Eigen::Matrix4d> moments(static_cast<size_t>(P), Eigen::Matrix4d::Zero());
  for (Index v = 0; v < x.rows(); ++v) {
    const Index p = L.patch[v];
    L.members[static_cast<size_t>(p)].push_back(v);
    Eigen::Vector4d h(x(v, 0), x(v, 1), x(v, 2), 1.0);
    L.centroid[static_cast<size_t>(p)] += h.head<3>();
    moments[static_cast<size_t>(p)].noalias() += h * h.transpose();
  }
  for (Index p = 0; p < P; ++p)
    L.centroid[static_cast<size_t>(p)] /= static_cast<double>(L.members[static_cast<size_t>(p)].size());
  std::vector<std::pair<Index, Index>> pairs;
  pairs.reserve(static_cast<size_t>(edges.rows()) / 4);
  for (Index e = 0; e < edges.rows(); ++e) {
    Index a = L.patch[edges(e, 0)], b = L.patch[edges(e, 1)];
    if (a == b) continue;
    if (a > b) std::swap(a, b);
    pairs.emplace_back(a, b);
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  L.pairs = pairs;
  L.neighbors.assign(static_cast<size_t>(P), {});
  L.virt.resize(pairs.size());
  L.rigidity_norm = 0.0;
  for (size_t k = 0; k < pairs.size(); ++k) {
    const Index a = pairs[k].first, b = pairs[k].second;
    L.neighbors[static_cast<size_t>(a)].push_back(b);
    L.neighbors[static_cast<size_t>(b)].push_back(a);
    // sum over v in P_a u P_b of f(x~_v) for any quadratic form f equals the sum over
    // four virtual points z_m with sum z_m z_m^T = S (eigen-decomposition of S).
    const Eigen::Matrix4d S = moments[static_cast<size_t>(a)] + moments[static_cast<size_t>(b)];
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(S);
    for (int m = 0; m < 4; ++m) {
      const double lam = std::max(0.0, es.eigenvalues()[m]);
      L.virt[k][static_cast<size_t>(m)] = std::sqrt(lam) * es.eigenvectors().col(m);
    }
    L.rigidity_norm += static_cast<double>(L.members[static_cast<size_t>(a)].size() +
                                           L.members[static_cast<size_t>(b)].size());
  }
  for (auto& n : L.neighbors) std::sort(n.begin(), n.end());
  if (L.rigidity_norm <= 0.0) L.rigidity_norm = 1.0;
  return L;
}

struct PatchState {
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t;
};

/// Blended output positions: own patch plus neighbouring patches, Gaussian weights.
RowMatrixX3d blend(const Eigen::Ref<const RowMatrixX3d>& x, const Level& L, const PatchState& s,
                   double sigma) {
  RowMatrixX3d y(x.rows(), 3);
  const double inv2s2 = 1.0 / (2.0 * sigma * sigma);
#pragma omp parallel for schedule(static)
  for (Index v = 0; v < x.rows(); ++v) {
    const Eigen::Vector3d xv = x.row(v).transpose();
    const Index p = L.patch[v];
    auto predict = [&](Index q, double& wsum, Eigen::Vector3d& acc) {
      const double w = std::exp(-(xv - L.centroid[static_cast<size_t>(q)]).squaredNorm() * inv2s2);
      acc += w * (s.R[static_cast<size_t>(q)] * xv + s.t[static_cast<size_t>(q)]);
      wsum += w;
    };
    double wsum = 0.0;
    Eigen::Vector3d acc = Eigen::Vector3d::Zero();
    predict(p, wsum, acc);
    for (Index q : L.neighbors[static_cast<size_t>(p)]) predict(q, wsum, acc);
    if (wsum > 1e-300) {
      y.row(v) = (acc / wsum).transpose();
    } else {
      y.row(v) = (s.R[static_cast<size_t>(p)] * xv + s.t[static_cast<size_t>(p)]).transpose();
    }
  }
  return y;
}

/// Initialize each patch's transform by the rigid fit of its rest vertices to @p y.
/// The moments are centred on the patch's rest centroid, so that the rank of a patch of
/// one or two vertices is decided on its own extent, not on rounding errors of the
/// coordinates (which would give it a random rotation).
PatchState fit_patches(const Eigen::Ref<const RowMatrixX3d>& x, const RowMatrixX3d& y, const Level& L) {
  PatchState s;
  s.R.resize(static_cast<size_t>(L.num_patches));
  s.t.resize(static_cast<size_t>(L.num_patches));
#pragma omp parallel for schedule(dynamic, 8)
  for (Index p = 0; p < L.num_patches; ++p) {
    const Eigen::Vector3d& o = L.centroid[static_cast<size_t>(p)];
    PairMoments m;
    for (Index v : L.members[static_cast<size_t>(p)]) m.add(x.row(v).transpose() - o, y.row(v).transpose() - o);
    const RigidFit fit = fit_rigid(m, o);
    s.R[static_cast<size_t>(p)] = fit.transform.topLeftCorner<3, 3>();
    s.t[static_cast<size_t>(p)] = fit.transform.topRightCorner<3, 1>();
  }
  return s;
}

std::vector<Index> stride_samples(Index n, Index count) {
  std::vector<Index> out;
  if (count >= n) {
    out.resize(static_cast<size_t>(n));
    for (Index i = 0; i < n; ++i) out[static_cast<size_t>(i)] = i;
    return out;
  }
  out.resize(static_cast<size_t>(count));
  for (Index i = 0; i < count; ++i)
    out[static_cast<size_t>(i)] = static_cast<Index>((static_cast<double>(i) + 0.5) * static_cast<double>(n) /
                                                     static_cast<double>(count));
  return out;
}

/// Add one data pair to a patch's normal equations: predicted point a (rotation centre
/// gp), target y with normal n, weight w.
inline void add_pair(Matrix6d& H, Vector6d& g, const Eigen::Vector3d& a, const Eigen::Vector3d& gp,
                     const Eigen::Vector3d& y, const Eigen::Vector3d& n, double w, double w_pp) {
  const Eigen::Vector3d d = a - gp;
  const Eigen::Vector3d e = a - y;
  // point to plane
  Vector6d j;
  j.head<3>() = d.cross(n);
  j.tail<3>() = n;
  const double r = n.dot(e);
  H.noalias() += w * j * j.transpose();
  g.noalias() += (w * r) * j;
  // point to point: J = [-[d]x, I]
  if (w_pp > 0.0) {
    const double ww = w * w_pp;
    const Eigen::Matrix3d D = skew(d);
    H.topLeftCorner<3, 3>() += ww * (d.squaredNorm() * Eigen::Matrix3d::Identity() - d * d.transpose());
    H.topRightCorner<3, 3>() += ww * D;
    H.bottomLeftCorner<3, 3>() -= ww * D;
    H.bottomRightCorner<3, 3>() += ww * Eigen::Matrix3d::Identity();
    g.head<3>() += ww * d.cross(e);
    g.tail<3>() += ww * e;
  }
}

/// The two nearest tree points of each query: the nearest's index and squared distance,
/// and the gap between the second's squared distance and the first's (infinite when the
/// tree holds one point).
struct TwoNearest {
  VectorXi index;
  Eigen::VectorXd dist_sq, gap_sq;
};

/// @p sorted holds the queries in the order @p order (row r is query order[r]).
void two_nearest(const KdTree& tree, const RowMatrixX3d& sorted, const std::vector<Index>& order, TwoNearest& out) {
  const Index n = sorted.rows();
  out.index.resize(n);
  out.dist_sq.resize(n);
  out.gap_sq.resize(n);
  const int k = tree.size() >= 2 ? 2 : 1;
  RowMatrixXi idx;
  RowMatrixXd d;
  tree.k_nearest(sorted, k, idx, d);
  for (Index r = 0; r < n; ++r) {
    const Index q = order[static_cast<size_t>(r)];
    out.index[q] = idx(r, 0);
    out.dist_sq[q] = d(r, 0);
    out.gap_sq[q] = k == 2 ? d(r, 1) - d(r, 0) : std::numeric_limits<double>::infinity();
  }
}

/// Stable counting sort of items by key in [0, num_keys): offsets [num_keys + 1] and the
/// items of key p at list[offsets[p] .. offsets[p + 1]), in increasing item order.
void bucket(const std::vector<Index>& key, Index num_keys, std::vector<Index>& offsets, std::vector<Index>& list) {
  offsets.assign(static_cast<size_t>(num_keys) + 1, 0);
  for (Index k : key) ++offsets[static_cast<size_t>(k) + 1];
  for (Index p = 0; p < num_keys; ++p) offsets[static_cast<size_t>(p) + 1] += offsets[static_cast<size_t>(p)];
  list.resize(key.size());
  std::vector<Index> next(offsets.begin(), offsets.end() - 1);
  for (size_t i = 0; i < key.size(); ++i) list[static_cast<size_t>(next[static_cast<size_t>(key[i])]++)] = static_cast<Index>(i);
}

/// Block-Jacobi preconditioned conjugate gradients on the patch system: diagonal 6x6
/// blocks @p D, off-diagonal blocks Hoff[k] at (pairs[k].first, pairs[k].second) and
/// their transposes. Starts from zero and runs exactly @p iterations iterations (no
/// tolerance test: the result is a continuous function of the system), stopping earlier
/// only once the residual is exactly zero.
Eigen::VectorXd block_pcg(const std::vector<Matrix6d>& D, const std::vector<std::pair<Index, Index>>& pairs,
                          const std::vector<Matrix6d>& Hoff, const Eigen::VectorXd& b, int iterations) {
  const Index P = static_cast<Index>(D.size());
  std::vector<Eigen::LLT<Matrix6d>> pre(static_cast<size_t>(P));
  for (Index p = 0; p < P; ++p) pre[static_cast<size_t>(p)].compute(D[static_cast<size_t>(p)]);
  auto apply = [&](const Eigen::VectorXd& x, Eigen::VectorXd& y) {
    for (Index p = 0; p < P; ++p) y.segment<6>(6 * p).noalias() = D[static_cast<size_t>(p)] * x.segment<6>(6 * p);
    for (size_t k = 0; k < pairs.size(); ++k) {
      const Index a = pairs[k].first, c = pairs[k].second;
      y.segment<6>(6 * a).noalias() += Hoff[k] * x.segment<6>(6 * c);
      y.segment<6>(6 * c).noalias() += Hoff[k].transpose() * x.segment<6>(6 * a);
    }
  };
  auto precondition = [&](const Eigen::VectorXd& r, Eigen::VectorXd& z) {
    for (Index p = 0; p < P; ++p) z.segment<6>(6 * p) = pre[static_cast<size_t>(p)].solve(r.segment<6>(6 * p));
  };
  Eigen::VectorXd x = Eigen::VectorXd::Zero(b.size()), r = b, z(b.size()), Ad(b.size());
  precondition(r, z);
  Eigen::VectorXd d = z;
  double rz = r.dot(z);
  for (int it = 0; it < iterations; ++it) {
    apply(d, Ad);
    const double dAd = d.dot(Ad);
    if (!(dAd > 0.0) || !(rz > 0.0)) break;  // exactly solved
    const double alpha = rz / dAd;
    x.noalias() += alpha * d;
    r.noalias() -= alpha * Ad;
    precondition(r, z);
    const double rz_new = r.dot(z);
    d = z + (rz_new / rz) * d;
    rz = rz_new;
  }
  return x;
}

/// Weight of a pair whose squared distance is @p u times the largest allowed one: 1 up to
/// u = 1/2, then falling linearly to 0 at u = 1. Flat first: a biweight (1 - u)^2, which
/// also discounts the long pairs of a fast limb, left parts of limbs behind on gallops.
inline double distance_weight(double u) {
  if (!(u < 1.0)) return 0.0;
  return u <= 0.5 ? 1.0 : 2.0 * (1.0 - u);
}

/// Weight of a pair whose normals have cosine @p c: 0 at or below @p cos_max, rising
/// linearly in the cosine to 1 for parallel normals.
inline double normal_weight(double c, double cos_max) {
  if (!(c > cos_max)) return 0.0;
  return std::min(1.0, (c - cos_max) / (1.0 - cos_max));
}

/// Weight of a pair whose squared distances to the first and second nearest points
/// differ by @p gap_sq, with @p inv_gap0 = 1 / (kTieGapEdgesSq * edge^2).
inline double tie_weight(double gap_sq, double inv_gap0) { return std::min(1.0, gap_sq * inv_gap0); }

}  // namespace

namespace {
/// geodesic_patches on a prebuilt adjacency, with distances in integer multiples of
/// @p quantum (see kGeodesicQuantumEdges). The farthest vertex is kept in a lazy max-heap
/// (stale entries skipped), so the cost is that of the Dijkstra updates. Exact ties go to
/// the larger vertex index (farthest vertex) and to the earlier centre (ownership).
VectorXi geodesic_patches_adj(const Eigen::Ref<const RowMatrixX3d>& vertices, const Adjacency& adj,
                              double radius, double quantum, std::vector<Index>* centers_out) {
  using Dist = std::int64_t;
  const Index V = vertices.rows();
  const Dist inf = std::numeric_limits<Dist>::max();
  const double q = quantum > 0.0 ? quantum : 1.0;
  const double cap = 4.0e18;  // quanta (< 2^62): no path of capped edges overflows
  const double max_edge = cap / static_cast<double>(std::max<Index>(V, 1));
  std::vector<Dist> length(adj.neighbors.size());
  for (Index u = 0; u < V; ++u)
    for (Index k = adj.offsets[static_cast<size_t>(u)]; k < adj.offsets[static_cast<size_t>(u) + 1]; ++k) {
      const double len = (vertices.row(u) - vertices.row(adj.neighbors[static_cast<size_t>(k)])).norm() / q;
      length[static_cast<size_t>(k)] = static_cast<Dist>(std::llround(std::min(len, max_edge)));
    }
  const Dist radius_q = radius / q < cap ? static_cast<Dist>(std::floor(radius / q)) : inf;
  std::vector<Dist> dist(static_cast<size_t>(V), inf);
  VectorXi owner = VectorXi::Constant(V, -1);
  std::vector<Index> centers;
  using Item = std::pair<Dist, Index>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;  // Dijkstra (min)
  std::priority_queue<Item> far;                                          // farthest (max)
  Index next_unreached = 0;  // unreached vertices (inf) are taken in index order
  while (true) {
    Index best = -1;
    while (next_unreached < V && dist[static_cast<size_t>(next_unreached)] != inf) ++next_unreached;
    if (next_unreached < V) {
      best = next_unreached;
    } else {
      while (!far.empty() && far.top().first != dist[static_cast<size_t>(far.top().second)]) far.pop();
      if (far.empty() || far.top().first <= radius_q) break;
      best = far.top().second;
      far.pop();
    }
    const Index pid = static_cast<Index>(centers.size());
    centers.push_back(best);
    dist[static_cast<size_t>(best)] = 0;
    owner[best] = pid;
    heap.emplace(0, best);
    while (!heap.empty()) {
      const auto [d, u] = heap.top();
      heap.pop();
      if (d > dist[static_cast<size_t>(u)]) continue;
      for (Index k = adj.offsets[static_cast<size_t>(u)]; k < adj.offsets[static_cast<size_t>(u) + 1]; ++k) {
        const Index w = adj.neighbors[static_cast<size_t>(k)];
        const Dist nd = d + length[static_cast<size_t>(k)];
        if (nd < dist[static_cast<size_t>(w)]) {
          dist[static_cast<size_t>(w)] = nd;
          owner[w] = pid;
          heap.emplace(nd, w);
          far.emplace(nd, w);
        }
      }
    }
  }
  if (centers_out) *centers_out = std::move(centers);
  return owner;
}
}  // namespace

RowMatrixX3d vertex_normals(const Eigen::Ref<const RowMatrixX3d>& vertices,
                            const Eigen::Ref<const RowMatrixX3i>& faces) {
  check_faces(faces, vertices.rows(), "vertex_normals:");
  RowMatrixX3d n = RowMatrixX3d::Zero(vertices.rows(), 3);
  Eigen::VectorXd scale = Eigen::VectorXd::Zero(vertices.rows());  // summed |b - a| |c - a|
  for (Index f = 0; f < faces.rows(); ++f) {
    const Eigen::Vector3d a = vertices.row(faces(f, 0)), b = vertices.row(faces(f, 1)),
                          c = vertices.row(faces(f, 2));
    const Eigen::Vector3d fn = (b - a).cross(c - a);  // twice the area times the unit normal
    const double s = (b - a).norm() * (c - a).norm();
    for (int k = 0; k < 3; ++k) {
      n.row(faces(f, k)) += fn.transpose();
      scale[faces(f, k)] += s;
    }
  }
  for (Index v = 0; v < n.rows(); ++v) {
    const double len = n.row(v).norm();
    // a sliver's cross product is rounding noise: its direction would flip with the units
    if (len > kDegenerateNormal * scale[v]) {
      n.row(v) /= len;
    } else {
      n.row(v).setZero();
    }
  }
  return n;
}

VectorXi geodesic_patches(const Eigen::Ref<const RowMatrixX3d>& vertices,
                          const Eigen::Ref<const RowMatrixX2i>& edges, double radius,
                          std::vector<Index>* centers_out) {
  const double quantum = mean_edge_length(vertices, edges) * kGeodesicQuantumEdges;
  return geodesic_patches_adj(vertices, vertex_adjacency(edges, vertices.rows()), radius, quantum, centers_out);
}

RegisterResult register_meshes(const Eigen::Ref<const RowMatrixX3d>& xs_in,
                               const Eigen::Ref<const RowMatrixX3i>& fs,
                               const Eigen::Ref<const RowMatrixX3d>& xt_in,
                               const Eigen::Ref<const RowMatrixX3i>& ft,
                               const RegisterOptions& opt, const RowMatrixX3d* initial,
                               const RowMatrixX3d* predicted) {
  if (xs_in.rows() < 1 || xt_in.rows() < 1)
    throw std::invalid_argument("register_meshes needs #Vs >= 1 and #Vt >= 1, got " +
                                std::to_string(xs_in.rows()) + " and " + std::to_string(xt_in.rows()));
  if (!xs_in.allFinite() || !xt_in.allFinite())
    throw std::invalid_argument("register_meshes: vertex coordinates must be finite");
  check_faces(fs, xs_in.rows(), "register_meshes: source");
  check_faces(ft, xt_in.rows(), "register_meshes: target");
  if (opt.patch_radii.empty()) throw std::invalid_argument("RegisterOptions.patch_radii must not be empty");
  if (opt.iterations_per_level < 1 || opt.gauss_newton_steps < 1 || opt.cg_iterations < 1)
    throw std::invalid_argument(
        "RegisterOptions: iterations_per_level, gauss_newton_steps and cg_iterations must be >= 1");
  if (opt.rigidity_weight < 0.0 || opt.point_to_point_weight < 0.0 || opt.target_to_source_weight < 0.0 ||
      !(opt.robust_rigidity >= 0.0))
    throw std::invalid_argument("RegisterOptions: weights must be >= 0");
  if (!(opt.max_normal_angle_deg > 0.0 && opt.max_normal_angle_deg <= 180.0))
    throw std::invalid_argument("RegisterOptions.max_normal_angle_deg must satisfy 0 < angle <= 180");
  if (!(opt.max_distance_factor > 0.0)) throw std::invalid_argument("RegisterOptions.max_distance_factor must be > 0");
  if (initial != nullptr && (initial->rows() != xs_in.rows() || !initial->allFinite()))
    throw std::invalid_argument("register_meshes: initial positions must be finite, one row per source vertex (" +
                                std::to_string(xs_in.rows()) + "), got " + std::to_string(initial->rows()));
  if (predicted != nullptr && (predicted->rows() != xs_in.rows() || !predicted->allFinite()))
    throw std::invalid_argument("register_meshes: predicted positions must be finite, one row per source vertex (" +
                                std::to_string(xs_in.rows()) + "), got " + std::to_string(predicted->rows()));

#ifdef _OPENMP
  const int saved_threads = omp_get_max_threads();
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  struct Restore {
    int n;
    ~Restore() { omp_set_num_threads(n); }
  } restore{saved_threads};
#endif

  const Index Vs = xs_in.rows(), Vt = xt_in.rows();
  const RowMatrixX2i edges = fs.rows() > 0 ? mesh_edges(fs, Vs) : RowMatrixX2i(0, 2);
  const RowMatrixX2i target_edges = ft.rows() > 0 ? mesh_edges(ft, Vt) : RowMatrixX2i(0, 2);

  // Everything runs in the source's own frame (centred on its surface centroid, unit
  // surface area), so the result is similarity-equivariant up to rounding.
  const MeshStats input_stats = mesh_stats(xs_in, fs, edges);
  const Eigen::RowVector3d origin = input_stats.centroid.transpose();
  double unit = input_stats.area > 0.0 ? std::sqrt(input_stats.area) : input_stats.moment_diagonal;
  if (!(unit > 0.0) || !std::isfinite(unit)) unit = 1.0;
  const double inv_unit = 1.0 / unit;
  auto to_frame = [&](const Eigen::Ref<const RowMatrixX3d>& x) {
    return RowMatrixX3d((x.rowwise() - origin) * inv_unit);
  };
  const RowMatrixX3d xs = to_frame(xs_in), xt = to_frame(xt_in);
  RowMatrixX3d initial_frame, predicted_frame;
  if (initial != nullptr) initial_frame = to_frame(*initial);
  if (predicted != nullptr) predicted_frame = to_frame(*predicted);

  const MeshStats stats = mesh_stats(xs, fs, edges);
  const Adjacency adjacency = vertex_adjacency(edges, Vs);
  const double diag = std::max(stats.moment_diagonal, 1e-300);
  const double edge_len = stats.mean_edge > 0.0 ? stats.mean_edge : diag * 1e-3;
  const double scale = stats.area > 0.0 ? std::sqrt(stats.area) : diag;
  const double target_mean_edge = mean_edge_length(xt, target_edges);
  const double target_edge_len = target_mean_edge > 0.0 ? target_mean_edge : edge_len;
  const double quantum = edge_len * kGeodesicQuantumEdges;
  // tie ramps: source samples query the target, target samples the predicted source
  const double inv_gap_target = 1.0 / (kTieGapEdgesSq * target_edge_len * target_edge_len);
  const double inv_gap_source = 1.0 / (kTieGapEdgesSq * edge_len * edge_len);

  const Normals ns = reliable_normals(xs, fs);
  const Normals nt = reliable_normals(xt, ft);
  const KdTree target_tree(xt);
  const double cos_max = std::cos(opt.max_normal_angle_deg * M_PI / 180.0);

  RegisterResult result;
  result.mean_edge_length = stats.mean_edge * unit;
  const int num_levels = static_cast<int>(opt.patch_radii.size());
  // patch radius of a level; infinite for a rigid level (one patch per component)
  auto level_radius = [&](int lev) {
    const double f = opt.patch_radii[static_cast<size_t>(lev)];
    const bool rigid = !(f > 0.0) || f >= 1e6;
    return rigid ? std::numeric_limits<double>::infinity() : std::max(f * scale, opt.min_radius_edges * edge_len);
  };

  // One level of the coarse-to-fine ICP: the patches of L fitted to `start`, then the ICP
  // iterations. Leaves the patch transforms in s and the statistics in ls; returns the
  // blended positions.
  auto run_level = [&](int lev, const Level& L, const RowMatrixX3d& start, PatchState& s,
                       RegisterLevelStats& ls) -> RowMatrixX3d {
    const double radius = L.radius;
    const bool rigid_level = std::isinf(radius);
    s = fit_patches(xs, start, L);
    const Index P = L.num_patches;
    const double level_len = rigid_level ? diag : radius;
    const double inv_max_dist_sq = 1.0 / std::pow(opt.max_distance_factor * level_len, 2);
    const bool finest = lev == num_levels - 1 && opt.last_level_uses_every_vertex;
    const Index nsamp = std::max(opt.min_samples, opt.samples_per_patch * P);
    const std::vector<Index> src_samples = finest ? stride_samples(Vs, Vs) : stride_samples(Vs, nsamp);
    const Index tsamp = static_cast<Index>(std::llround(static_cast<double>(src_samples.size()) *
                                                         static_cast<double>(Vt) / static_cast<double>(Vs)));
    const std::vector<Index> tgt_samples =
        opt.target_to_source_weight > 0.0 ? stride_samples(Vt, std::max<Index>(1, tsamp)) : std::vector<Index>();
    const Index ns_samp = static_cast<Index>(src_samples.size()), nt_samp = static_cast<Index>(tgt_samples.size());
    // The nearest-neighbour queries of both data terms run in the spatial order of the
    // samples (computed once per level: the source samples' order on the undeformed
    // source, which the deformation barely changes); the answers do not depend on it.
    std::vector<Index> src_order, tgt_order;
    {
      RowMatrixX3d q(ns_samp, 3);
      for (Index i = 0; i < ns_samp; ++i) q.row(i) = xs.row(src_samples[static_cast<size_t>(i)]);
      src_order = spatial_order(q);
    }
    RowMatrixX3d tgt_sorted(nt_samp, 3);
    {
      RowMatrixX3d q(nt_samp, 3);
      for (Index i = 0; i < nt_samp; ++i) q.row(i) = xt.row(tgt_samples[static_cast<size_t>(i)]);
      tgt_order = spatial_order(q);
      for (Index r = 0; r < nt_samp; ++r) tgt_sorted.row(r) = q.row(tgt_order[static_cast<size_t>(r)]);
    }
    // Source samples grouped by patch (fixed for the level): each patch sums its own
    // pairs in sample order, so the sums do not depend on the thread count.
    std::vector<Index> src_offsets, src_list;
    {
      std::vector<Index> key(static_cast<size_t>(ns_samp));
      for (Index i = 0; i < ns_samp; ++i) key[static_cast<size_t>(i)] = L.patch[src_samples[static_cast<size_t>(i)]];
      bucket(key, P, src_offsets, src_list);
    }
    std::vector<Index> tgt_offsets, tgt_list;
    TwoNearest src_nn, tgt_nn;
    Eigen::VectorXd src_w(ns_samp), tgt_w(nt_samp);
    RowMatrixX3d src_sorted(ns_samp, 3);

    // sparsity pattern: diagonal blocks + neighbouring pairs
    std::vector<Eigen::Triplet<double>> trip;
    Eigen::SparseMatrix<double> H(6 * P, 6 * P);
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
    bool analysed = false;

    std::vector<Matrix6d> Hp(static_cast<size_t>(P));
    std::vector<Vector6d> gp(static_cast<size_t>(P));
    // per patch: data weight, weighted squared distance and weight of the source pairs
    std::vector<std::array<double, 3>> sums(static_cast<size_t>(P));
    ls = RegisterLevelStats();
    ls.radius = radius;
    ls.num_patches = P;

    RowMatrixX3d pred(Vs, 3);
    RowMatrixX3d pred_n(Vs, 3);
    for (int it = 0; it < opt.iterations_per_level; ++it) {
      // 1. predictions with the own patch
#pragma omp parallel for schedule(static)
      for (Index v = 0; v < Vs; ++v) {
        const size_t p = static_cast<size_t>(L.patch[v]);
        pred.row(v) = (s.R[p] * xs.row(v).transpose() + s.t[p]).transpose();
        pred_n.row(v) = (s.R[p] * ns.unit.row(v).transpose()).transpose();
      }
      if (nt_samp > 0) {
        // the target samples' nearest predicted source vertices: fixed for the iteration
        const KdTree source_tree(pred);
        two_nearest(source_tree, tgt_sorted, tgt_order, tgt_nn);
#pragma omp parallel for schedule(static)
        for (Index i = 0; i < nt_samp; ++i) {
          const Index j = tgt_samples[static_cast<size_t>(i)];
          const Index v = tgt_nn.index[i];
          const double c = nt.unit.row(j).dot(pred_n.row(v));
          tgt_w[i] = opt.target_to_source_weight * nt.reliability[j] * ns.reliability[v] *
                     distance_weight(tgt_nn.dist_sq[i] * inv_max_dist_sq) * normal_weight(c, cos_max) *
                     tie_weight(tgt_nn.gap_sq[i], inv_gap_source);
        }
        std::vector<Index> key(static_cast<size_t>(nt_samp));
        for (Index i = 0; i < nt_samp; ++i) key[static_cast<size_t>(i)] = L.patch[tgt_nn.index[i]];
        bucket(key, P, tgt_offsets, tgt_list);
      }
      for (int gn = 0; gn < opt.gauss_newton_steps; ++gn) {
        if (gn > 0) {
#pragma omp parallel for schedule(static)
          for (Index v = 0; v < Vs; ++v) {
            const size_t p = static_cast<size_t>(L.patch[v]);
            pred.row(v) = (s.R[p] * xs.row(v).transpose() + s.t[p]).transpose();
          }
        }
        std::vector<Eigen::Vector3d> g_center(static_cast<size_t>(P));
        for (Index p = 0; p < P; ++p)
          g_center[static_cast<size_t>(p)] = s.R[static_cast<size_t>(p)] * L.centroid[static_cast<size_t>(p)] +
                                             s.t[static_cast<size_t>(p)];
#pragma omp parallel for schedule(static)
        for (Index r = 0; r < ns_samp; ++r)
          src_sorted.row(r) = pred.row(src_samples[static_cast<size_t>(src_order[static_cast<size_t>(r)])]);
        two_nearest(target_tree, src_sorted, src_order, src_nn);
        // 2. data pairs, each weighted continuously (distance, normals, near ties, normal
        // reliability): no pair enters or leaves with a jump
#pragma omp parallel for schedule(static)
        for (Index i = 0; i < ns_samp; ++i) {
          const Index v = src_samples[static_cast<size_t>(i)];
          const Index j = src_nn.index[i];
          const double c = nt.unit.row(j).dot(pred_n.row(v));
          src_w[i] = ns.reliability[v] * nt.reliability[j] * distance_weight(src_nn.dist_sq[i] * inv_max_dist_sq) *
                     normal_weight(c, cos_max) * tie_weight(src_nn.gap_sq[i], inv_gap_target);
        }
#pragma omp parallel for schedule(dynamic, 16)
        for (Index p = 0; p < P; ++p) {
          const size_t q = static_cast<size_t>(p);
          Matrix6d& Hq = Hp[q];
          Vector6d& gq = gp[q];
          Hq.setZero();
          gq.setZero();
          double wsum = 0.0, sq = 0.0, wsrc = 0.0;
          for (Index k = src_offsets[q]; k < src_offsets[q + 1]; ++k) {
            const Index i = src_list[static_cast<size_t>(k)];
            const double w = src_w[i];
            if (!(w > 0.0)) continue;
            const Index v = src_samples[static_cast<size_t>(i)], j = src_nn.index[i];
            add_pair(Hq, gq, pred.row(v).transpose(), g_center[q], xt.row(j).transpose(), nt.unit.row(j).transpose(),
                     w, opt.point_to_point_weight);
            wsum += w;
            wsrc += w;
            sq += w * src_nn.dist_sq[i];
          }
          if (nt_samp > 0)
            for (Index k = tgt_offsets[q]; k < tgt_offsets[q + 1]; ++k) {
              const Index i = tgt_list[static_cast<size_t>(k)];
              const double w = tgt_w[i];
              if (!(w > 0.0)) continue;
              const Index j = tgt_samples[static_cast<size_t>(i)], v = tgt_nn.index[i];
              add_pair(Hq, gq, pred.row(v).transpose(), g_center[q], xt.row(j).transpose(),
                       nt.unit.row(j).transpose(), w, opt.point_to_point_weight);
              wsum += w;
            }
          sums[q] = {wsum, sq, wsrc};
        }
        double weight = 0.0, sq_sum = 0.0, src_weight = 0.0;
        for (Index p = 0; p < P; ++p) {
          weight += sums[static_cast<size_t>(p)][0];
          sq_sum += sums[static_cast<size_t>(p)][1];
          src_weight += sums[static_cast<size_t>(p)][2];
        }
        ls.accepted = src_weight / static_cast<double>(ns_samp);
        ls.rms = src_weight > 0.0 ? std::sqrt(sq_sum / src_weight) : 0.0;
        const double wd = weight > 0.0 ? 1.0 / weight : 0.0;
        for (Index p = 0; p < P; ++p) {
          Hp[static_cast<size_t>(p)] *= wd;
          gp[static_cast<size_t>(p)] *= wd;
        }
        // 3. rigidity between neighbouring patches (exact via virtual points)
        const double wr = opt.rigidity_weight / L.rigidity_norm;
        // Robust rigidity (iteratively reweighted): a pair whose patches disagree much
        // more than the typical pair (rms over its vertices, against the median over all
        // pairs) is weighted by the Cauchy factor 1 / (1 + (e / (c * median))^2), so that
        // articulations are not smoothed over; c = robust_rigidity, 0 = quadratic.
        std::vector<double> pair_w(L.pairs.size(), 1.0);
        if (opt.robust_rigidity > 0.0 && L.pairs.size() > 1) {
          std::vector<double> e2(L.pairs.size());
          for (size_t k = 0; k < L.pairs.size(); ++k) {
            const size_t a = static_cast<size_t>(L.pairs[k].first), b = static_cast<size_t>(L.pairs[k].second);
            double sqd = 0.0;
            for (const Eigen::Vector4d& z : L.virt[k]) {
              const Eigen::Vector3d zx = z.head<3>();
              sqd += ((s.R[a] * zx + s.t[a] * z[3]) - (s.R[b] * zx + s.t[b] * z[3])).squaredNorm();
            }
            e2[k] = sqd / static_cast<double>(L.members[a].size() + L.members[b].size());
          }
          std::vector<double> sorted = e2;
          std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
          const double med = sorted[sorted.size() / 2];
          const double scale2 = opt.robust_rigidity * opt.robust_rigidity * med;
          if (scale2 > 0.0)
            for (size_t k = 0; k < L.pairs.size(); ++k) pair_w[k] = 1.0 / (1.0 + e2[k] / scale2);
        }
        std::vector<Matrix6d> Hoff(L.pairs.size());
        for (size_t k = 0; k < L.pairs.size(); ++k) {
          const size_t a = static_cast<size_t>(L.pairs[k].first), b = static_cast<size_t>(L.pairs[k].second);
          const double wk = wr * pair_w[k];
          Matrix6d Haa = Matrix6d::Zero(), Hbb = Matrix6d::Zero(), Hab = Matrix6d::Zero();
          Vector6d ga = Vector6d::Zero(), gb = Vector6d::Zero();
          for (const Eigen::Vector4d& z : L.virt[k]) {
            const Eigen::Vector3d zx = z.head<3>();
            const double z3 = z[3];
            const Eigen::Vector3d pa = s.R[a] * zx + s.t[a] * z3, pb = s.R[b] * zx + s.t[b] * z3;
            const Eigen::Vector3d da = pa - g_center[a] * z3, db = pb - g_center[b] * z3;
            const Eigen::Vector3d e0 = pa - pb;
            Eigen::Matrix<double, 3, 6> Ja, Jb;
            Ja << -skew(da), z3 * Eigen::Matrix3d::Identity();
            Jb << skew(db), -z3 * Eigen::Matrix3d::Identity();
            Haa.noalias() += Ja.transpose() * Ja;
            Hbb.noalias() += Jb.transpose() * Jb;
            Hab.noalias() += Ja.transpose() * Jb;
            ga.noalias() += Ja.transpose() * e0;
            gb.noalias() += Jb.transpose() * e0;
          }
          Hp[a] += wk * Haa;
          Hp[b] += wk * Hbb;
          gp[a] += wk * ga;
          gp[b] += wk * gb;
          Hoff[k] = wk * Hab;
        }
        // 4. assemble and solve H dx = -g: sparse LDLT, or a fixed number of conjugate
        // gradient iterations on the finer levels (no tolerance test, which would jump)
        double mean_diag = 0.0;
        for (Index p = 0; p < P; ++p) mean_diag += Hp[static_cast<size_t>(p)].diagonal().sum();
        mean_diag /= static_cast<double>(6 * P);
        const double mu = opt.damping * mean_diag + 1e-300;
        for (Index p = 0; p < P; ++p) Hp[static_cast<size_t>(p)].diagonal().array() += mu;
        Eigen::VectorXd rhs(6 * P);
        for (Index p = 0; p < P; ++p) rhs.segment<6>(6 * p) = -gp[static_cast<size_t>(p)];
        Eigen::VectorXd dx;
        if (P <= opt.direct_max_patches) {
          trip.clear();
          trip.reserve(static_cast<size_t>(36 * P) + 72 * L.pairs.size());
          for (Index p = 0; p < P; ++p) {
            const Matrix6d& B = Hp[static_cast<size_t>(p)];
            for (int r = 0; r < 6; ++r)
              for (int c = 0; c < 6; ++c) trip.emplace_back(6 * p + r, 6 * p + c, B(r, c));
          }
          for (size_t k = 0; k < L.pairs.size(); ++k) {
            const Index a = L.pairs[k].first, b = L.pairs[k].second;
            for (int r = 0; r < 6; ++r)
              for (int c = 0; c < 6; ++c) {
                trip.emplace_back(6 * a + r, 6 * b + c, Hoff[k](r, c));
                trip.emplace_back(6 * b + c, 6 * a + r, Hoff[k](r, c));
              }
          }
          H.setFromTriplets(trip.begin(), trip.end());
          if (!analysed) {
            solver.analyzePattern(H);
            analysed = true;
          }
          solver.factorize(H);
          if (solver.info() != Eigen::Success) {
            result.converged = false;
            result.message = "factorization failed at level " + std::to_string(lev) + ", iteration " +
                             std::to_string(it) + "; step skipped";
            break;
          }
          dx = solver.solve(rhs);
        } else {
          dx = block_pcg(Hp, L.pairs, Hoff, rhs, opt.cg_iterations);
        }
        for (Index p = 0; p < P; ++p) {
          const size_t q = static_cast<size_t>(p);
          const Eigen::Vector3d w = dx.segment<3>(6 * p), dt = dx.segment<3>(6 * p + 3);
          const double angle = w.norm();
          const Eigen::Matrix3d dR =
              angle > 0.0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
          s.R[q] = dR * s.R[q];
          s.t[q] = dR * (s.t[q] - g_center[q]) + g_center[q] + dt;
        }
      }
      ls.iterations = it + 1;
      if (!result.converged) break;
    }
    ls.radius *= unit;
    ls.rms *= unit;
    return blend(xs, L, s, opt.blend_sigma * (rigid_level ? diag : radius));
  };

  // How well positions y of the source cover the target: mean distance from y to the
  // nearest target vertex plus mean distance from the target vertices to the nearest of
  // y. A part registered onto the wrong limb lies on the surface (small first term) but
  // leaves the true limb's target vertices far from every registered vertex.
  // Both terms on min_samples evenly strided vertices (the same for every candidate): a
  // comparison, not a measurement, and a lost limb spans far more vertices than the stride.
  const std::vector<Index> cover_src = stride_samples(Vs, opt.min_samples);
  const std::vector<Index> cover_tgt = stride_samples(Vt, opt.min_samples);
  auto coverage_distance = [&](const RowMatrixX3d& y) {
    RowMatrixX3d ys(static_cast<Index>(cover_src.size()), 3);
    for (size_t i = 0; i < cover_src.size(); ++i) ys.row(static_cast<Index>(i)) = y.row(cover_src[i]);
    const KdTree tree(ys);
    const Index ns_cover = ys.rows(), nt_cover = static_cast<Index>(cover_tgt.size());
    Eigen::VectorXd to_target(ns_cover), to_source(nt_cover);
#pragma omp parallel for schedule(static)
    for (Index i = 0; i < ns_cover; ++i) {
      double d2 = 0.0;
      target_tree.nearest(ys.row(i).transpose(), &d2);
      to_target[i] = std::sqrt(d2);
    }
#pragma omp parallel for schedule(static)
    for (Index i = 0; i < nt_cover; ++i) {
      double d2 = 0.0;
      tree.nearest(xt.row(cover_tgt[static_cast<size_t>(i)]).transpose(), &d2);
      to_source[i] = std::sqrt(d2);
    }
    // summed in index order: the same value for any thread count
    double a = 0.0, b = 0.0;
    for (Index i = 0; i < ns_cover; ++i) a += to_target[i];
    for (Index i = 0; i < nt_cover; ++i) b += to_source[i];
    return a / static_cast<double>(ns_cover) + b / static_cast<double>(nt_cover);
  };

  // The predicted start joins at the first non-rigid level (its rigid levels would fit a
  // single motion to the prediction and discard its articulation).
  int first_soft = -1;
  for (int lev = 0; lev < num_levels && first_soft < 0; ++lev)
    if (!std::isinf(level_radius(lev))) first_soft = lev;

  // blended positions after the previous level (the first level fits its patches to them)
  RowMatrixX3d current = initial != nullptr ? initial_frame : xs;
  Level L;
  PatchState s;
  for (int lev = 0; lev < num_levels; ++lev) {
    L = build_level(xs, edges, adjacency, level_radius(lev), quantum);
    if (predicted != nullptr && lev == first_soft) {
      const double start_distance = coverage_distance(current);
      const double prediction_distance = coverage_distance(predicted_frame);
      result.start_distance = start_distance * unit;
      result.prediction_distance = prediction_distance * unit;
      if (prediction_distance <= start_distance) {
        current = predicted_frame;
        result.used_prediction = true;
      }
    }
    RegisterLevelStats ls;
    current = run_level(lev, L, current, s, ls);
    result.levels.push_back(ls);
    if (!result.converged) break;
  }

  // back to the input's frame: x = unit * x' + origin; T = Tr(origin) S(unit) T' S(1/unit) Tr(-origin)
  result.registered = (current * unit).rowwise() + origin;
  result.patch_of_vertex = L.patch;
  result.patch_transforms.resize(L.num_patches, 16);
  const Eigen::Vector3d o = origin.transpose();
  for (Index p = 0; p < L.num_patches; ++p) {
    Eigen::Matrix<double, 4, 4, Eigen::RowMajor> T = Eigen::Matrix<double, 4, 4, Eigen::RowMajor>::Identity();
    const Eigen::Matrix3d& R = s.R[static_cast<size_t>(p)];
    T.topLeftCorner<3, 3>() = R;
    T.topRightCorner<3, 1>() = unit * s.t[static_cast<size_t>(p)] + o - R * o;
    result.patch_transforms.row(p) = Eigen::Map<const Eigen::Matrix<double, 1, 16>>(T.data());
  }
  return result;
}

}  // namespace rigidseg
