#include "rigidseg/register.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>
#include <limits>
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

struct MeshStats {
  double mean_edge = 0.0;
  double area = 0.0;
};

MeshStats mesh_stats(const Eigen::Ref<const RowMatrixX3d>& v, const Eigen::Ref<const RowMatrixX3i>& f,
                     const RowMatrixX2i& edges) {
  MeshStats s;
  for (Index e = 0; e < edges.rows(); ++e) s.mean_edge += (v.row(edges(e, 0)) - v.row(edges(e, 1))).norm();
  if (edges.rows() > 0) s.mean_edge /= static_cast<double>(edges.rows());
  for (Index i = 0; i < f.rows(); ++i) {
    const Eigen::Vector3d a = v.row(f(i, 0)), b = v.row(f(i, 1)), c = v.row(f(i, 2));
    s.area += 0.5 * (b - a).cross(c - a).norm();
  }
  return s;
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
                              double radius, std::vector<Index>* centers_out);

Level build_level(const Eigen::Ref<const RowMatrixX3d>& x, const RowMatrixX2i& edges, const Adjacency& adj,
                  double radius) {
  Level L;
  L.radius = radius;
  std::vector<Index> centers;
  L.patch = geodesic_patches_adj(x, adj, radius, &centers);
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
PatchState fit_patches(const Eigen::Ref<const RowMatrixX3d>& x, const RowMatrixX3d& y, const Level& L) {
  PatchState s;
  s.R.resize(static_cast<size_t>(L.num_patches));
  s.t.resize(static_cast<size_t>(L.num_patches));
#pragma omp parallel for schedule(dynamic, 8)
  for (Index p = 0; p < L.num_patches; ++p) {
    PairMoments m;
    for (Index v : L.members[static_cast<size_t>(p)]) m.add(x.row(v).transpose(), y.row(v).transpose());
    const RigidFit fit = fit_rigid(m);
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

struct Accumulator {
  std::vector<Matrix6d> H;
  std::vector<Vector6d> g;
  double weight = 0.0;
  double sq_sum = 0.0;
  Index accepted = 0;
  void reset(Index P) {
    H.assign(static_cast<size_t>(P), Matrix6d::Zero());
    g.assign(static_cast<size_t>(P), Vector6d::Zero());
    weight = 0.0;
    sq_sum = 0.0;
    accepted = 0;
  }
};

/// Add one data pair: predicted point a of patch p (rotation centre gp), target y with
/// normal n, weight w.
inline void add_pair(Accumulator& acc, Index p, const Eigen::Vector3d& a, const Eigen::Vector3d& gp,
                     const Eigen::Vector3d& y, const Eigen::Vector3d& n, double w, double w_pp) {
  const Eigen::Vector3d d = a - gp;
  const Eigen::Vector3d e = a - y;
  // point to plane
  Vector6d j;
  j.head<3>() = d.cross(n);
  j.tail<3>() = n;
  const double r = n.dot(e);
  Matrix6d& H = acc.H[static_cast<size_t>(p)];
  Vector6d& g = acc.g[static_cast<size_t>(p)];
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
  acc.weight += w;
}

/// Block-Jacobi preconditioned conjugate gradients on the patch system: diagonal 6x6
/// blocks @p D, off-diagonal blocks Hoff[k] at (pairs[k].first, pairs[k].second) and
/// their transposes. Starts from zero; stops after @p max_iter iterations or once the
/// residual norm drops under @p tol times the right-hand side's.
Eigen::VectorXd block_pcg(const std::vector<Matrix6d>& D, const std::vector<std::pair<Index, Index>>& pairs,
                          const std::vector<Matrix6d>& Hoff, const Eigen::VectorXd& b, int max_iter, double tol) {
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
  Eigen::VectorXd x = Eigen::VectorXd::Zero(b.size()), r = b, z(b.size()), q(b.size()), Ap(b.size());
  precondition(r, z);
  Eigen::VectorXd d = z;
  double rz = r.dot(z);
  const double stop = tol * b.norm();
  for (int it = 0; it < max_iter && r.norm() > stop; ++it) {
    apply(d, Ap);
    const double dAd = d.dot(Ap);
    if (!(dAd > 0.0)) break;
    const double alpha = rz / dAd;
    x.noalias() += alpha * d;
    r.noalias() -= alpha * Ap;
    precondition(r, z);
    const double rz_new = r.dot(z);
    d = z + (rz_new / rz) * d;
    rz = rz_new;
  }
  return x;
}

}  // namespace

namespace {
/// geodesic_patches on a prebuilt adjacency. The farthest vertex is kept in a lazy
/// max-heap (stale entries skipped), so the cost is that of the Dijkstra updates.
VectorXi geodesic_patches_adj(const Eigen::Ref<const RowMatrixX3d>& vertices, const Adjacency& adj,
                              double radius, std::vector<Index>* centers_out) {
  const Index V = vertices.rows();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> dist(static_cast<size_t>(V), inf);
  VectorXi owner = VectorXi::Constant(V, -1);
  std::vector<Index> centers;
  using Item = std::pair<double, Index>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;  // Dijkstra (min)
  std::priority_queue<Item> far;                                          // farthest (max)
  Index next_unreached = 0;  // unreached vertices (inf) are taken in index order
  while (true) {
    Index best = -1;
    while (next_unreached < V && std::isfinite(dist[static_cast<size_t>(next_unreached)])) ++next_unreached;
    if (next_unreached < V) {
      best = next_unreached;
    } else {
      while (!far.empty() && far.top().first != dist[static_cast<size_t>(far.top().second)]) far.pop();
      if (far.empty() || far.top().first <= radius) break;
      best = far.top().second;
      far.pop();
    }
    const Index pid = static_cast<Index>(centers.size());
    centers.push_back(best);
    dist[static_cast<size_t>(best)] = 0.0;
    owner[best] = pid;
    heap.emplace(0.0, best);
    while (!heap.empty()) {
      const auto [d, u] = heap.top();
      heap.pop();
      if (d > dist[static_cast<size_t>(u)]) continue;
      for (Index k = adj.offsets[static_cast<size_t>(u)]; k < adj.offsets[static_cast<size_t>(u) + 1]; ++k) {
        const Index w = adj.neighbors[static_cast<size_t>(k)];
        const double nd = d + (vertices.row(u) - vertices.row(w)).norm();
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
  for (Index f = 0; f < faces.rows(); ++f) {
    const Eigen::Vector3d a = vertices.row(faces(f, 0)), b = vertices.row(faces(f, 1)),
                          c = vertices.row(faces(f, 2));
    const Eigen::Vector3d fn = (b - a).cross(c - a);  // twice the area times the unit normal
    for (int k = 0; k < 3; ++k) n.row(faces(f, k)) += fn.transpose();
  }
  for (Index v = 0; v < n.rows(); ++v) {
    const double len = n.row(v).norm();
    if (len > 0.0) n.row(v) /= len;
  }
  return n;
}

VectorXi geodesic_patches(const Eigen::Ref<const RowMatrixX3d>& vertices,
                          const Eigen::Ref<const RowMatrixX2i>& edges, double radius,
                          std::vector<Index>* centers_out) {
  return geodesic_patches_adj(vertices, vertex_adjacency(edges, vertices.rows()), radius, centers_out);
}

RegisterResult register_meshes(const Eigen::Ref<const RowMatrixX3d>& xs,
                               const Eigen::Ref<const RowMatrixX3i>& fs,
                               const Eigen::Ref<const RowMatrixX3d>& xt,
                               const Eigen::Ref<const RowMatrixX3i>& ft,
                               const RegisterOptions& opt, const RowMatrixX3d* initial,
                               const RowMatrixX3d* predicted) {
  if (xs.rows() < 1 || xt.rows() < 1)
    throw std::invalid_argument("register_meshes needs #Vs >= 1 and #Vt >= 1, got " +
                                std::to_string(xs.rows()) + " and " + std::to_string(xt.rows()));
  if (!xs.allFinite() || !xt.allFinite())
    throw std::invalid_argument("register_meshes: vertex coordinates must be finite");
  check_faces(fs, xs.rows(), "register_meshes: source");
  check_faces(ft, xt.rows(), "register_meshes: target");
  if (opt.patch_radii.empty()) throw std::invalid_argument("RegisterOptions.patch_radii must not be empty");
  if (opt.iterations_per_level < 1 || opt.gauss_newton_steps < 1)
    throw std::invalid_argument("RegisterOptions: iterations_per_level and gauss_newton_steps must be >= 1");
  if (opt.rigidity_weight < 0.0 || opt.point_to_point_weight < 0.0 || opt.target_to_source_weight < 0.0 ||
      !(opt.robust_rigidity >= 0.0))
    throw std::invalid_argument("RegisterOptions: weights must be >= 0");
  if (!(opt.max_normal_angle_deg > 0.0 && opt.max_normal_angle_deg <= 180.0))
    throw std::invalid_argument("RegisterOptions.max_normal_angle_deg must satisfy 0 < angle <= 180");
  if (!(opt.max_distance_factor > 0.0)) throw std::invalid_argument("RegisterOptions.max_distance_factor must be > 0");
  if (initial != nullptr && (initial->rows() != xs.rows() || !initial->allFinite()))
    throw std::invalid_argument("register_meshes: initial positions must be finite, one row per source vertex (" +
                                std::to_string(xs.rows()) + "), got " + std::to_string(initial->rows()));
  if (predicted != nullptr && (predicted->rows() != xs.rows() || !predicted->allFinite()))
    throw std::invalid_argument("register_meshes: predicted positions must be finite, one row per source vertex (" +
                                std::to_string(xs.rows()) + "), got " + std::to_string(predicted->rows()));

#ifdef _OPENMP
  const int saved_threads = omp_get_max_threads();
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  struct Restore {
    int n;
    ~Restore() { omp_set_num_threads(n); }
  } restore{saved_threads};
#endif

  const Index Vs = xs.rows(), Vt = xt.rows();
  const RowMatrixX2i edges = fs.rows() > 0 ? mesh_edges(fs, Vs) : RowMatrixX2i(0, 2);
  const MeshStats stats = mesh_stats(xs, fs, edges);
  const Adjacency adjacency = vertex_adjacency(edges, Vs);
  const Eigen::Vector3d lo = xs.colwise().minCoeff(), hi = xs.colwise().maxCoeff();
  const double diag = std::max((hi - lo).norm(), 1e-300);
  const double edge_len = stats.mean_edge > 0.0 ? stats.mean_edge : diag * 1e-3;
  const double scale = stats.area > 0.0 ? std::sqrt(stats.area) : diag;

  const RowMatrixX3d ns = vertex_normals(xs, fs);
  const RowMatrixX3d nt = vertex_normals(xt, ft);
  const KdTree target_tree(xt);
  const double cos_max = std::cos(opt.max_normal_angle_deg * M_PI / 180.0);

  RegisterResult result;
  result.mean_edge_length = stats.mean_edge;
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
    const double max_dist_sq = std::pow(opt.max_distance_factor * level_len, 2);
    const bool finest = lev == num_levels - 1 && opt.last_level_uses_every_vertex;
    const Index nsamp = std::max(opt.min_samples, opt.samples_per_patch * P);
    const std::vector<Index> src_samples = finest ? stride_samples(Vs, Vs) : stride_samples(Vs, nsamp);
    const Index tsamp = static_cast<Index>(std::llround(static_cast<double>(src_samples.size()) *
                                                         static_cast<double>(Vt) / static_cast<double>(Vs)));
    const std::vector<Index> tgt_samples =
        opt.target_to_source_weight > 0.0 ? stride_samples(Vt, std::max<Index>(1, tsamp)) : std::vector<Index>();
    // The nearest-neighbour queries of both data terms run in the spatial order of the
    // samples (computed once per level: the source samples' order on the undeformed
    // source, which the deformation barely changes), then the pairs are accumulated in
    // sample order, as before: the order speeds the queries and changes no result.
    RowMatrixX3d src_query(static_cast<Index>(src_samples.size()), 3);
    for (size_t i = 0; i < src_samples.size(); ++i) src_query.row(static_cast<Index>(i)) = xs.row(src_samples[i]);
    const std::vector<Index> src_order = spatial_order(src_query);
    RowMatrixX3d tgt_query(static_cast<Index>(tgt_samples.size()), 3);
    for (size_t i = 0; i < tgt_samples.size(); ++i) tgt_query.row(static_cast<Index>(i)) = xt.row(tgt_samples[i]);
    const std::vector<Index> tgt_order = spatial_order(tgt_query);
    VectorXi src_nearest, tgt_nearest;
    Eigen::VectorXd src_dist_sq, tgt_dist_sq;

    // sparsity pattern: diagonal blocks + neighbouring pairs
    std::vector<Eigen::Triplet<double>> trip;
    Eigen::SparseMatrix<double> H(6 * P, 6 * P);
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
    bool analysed = false;

    int nthreads = 1;
#ifdef _OPENMP
    nthreads = omp_get_max_threads();
#endif
    std::vector<Accumulator> accs(static_cast<size_t>(nthreads));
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
        pred_n.row(v) = (s.R[p] * ns.row(v).transpose()).transpose();
      }
      std::unique_ptr<KdTree> source_tree;
      if (!tgt_samples.empty()) {
        // the target samples' nearest predicted source vertices: fixed for the iteration
        source_tree = std::make_unique<KdTree>(pred);
        source_tree->nearest(tgt_query, tgt_order, tgt_nearest, tgt_dist_sq);
      }
      double move = 0.0;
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
        for (auto& a : accs) a.reset(P);
#pragma omp parallel for schedule(static)
        for (size_t i = 0; i < src_samples.size(); ++i) src_query.row(static_cast<Index>(i)) = pred.row(src_samples[i]);
        target_tree.nearest(src_query, src_order, src_nearest, src_dist_sq);
        // 2. data pairs (correspondences are re-estimated once per ICP iteration; with
        // several Gauss-Newton steps they are re-used, only the predictions move)
#pragma omp parallel
        {
          int tid = 0;
#ifdef _OPENMP
          tid = omp_get_thread_num();
#endif
          Accumulator& acc = accs[static_cast<size_t>(tid)];
#pragma omp for schedule(static)
          for (size_t i = 0; i < src_samples.size(); ++i) {
            const Index v = src_samples[i];
            const Eigen::Vector3d a = pred.row(v).transpose();
            const double d2 = src_dist_sq[static_cast<Index>(i)];
            const Index j = src_nearest[static_cast<Index>(i)];
            if (d2 > max_dist_sq) continue;
            const Eigen::Vector3d n = nt.row(j).transpose();
            if (n.dot(pred_n.row(v).transpose()) < cos_max) continue;
            const Index p = L.patch[v];
            add_pair(acc, p, a, g_center[static_cast<size_t>(p)], xt.row(j).transpose(), n, 1.0,
                     opt.point_to_point_weight);
            acc.sq_sum += d2;
            acc.accepted += 1;
          }
          if (source_tree) {
#pragma omp for schedule(static)
            for (size_t i = 0; i < tgt_samples.size(); ++i) {
              const Index j = tgt_samples[i];
              const Eigen::Vector3d y = xt.row(j).transpose();
              const double d2 = tgt_dist_sq[static_cast<Index>(i)];
              const Index v = tgt_nearest[static_cast<Index>(i)];
              if (d2 > max_dist_sq) continue;
              const Eigen::Vector3d n = nt.row(j).transpose();
              if (n.dot(pred_n.row(v).transpose()) < cos_max) continue;
              const Index p = L.patch[v];
              add_pair(acc, p, pred.row(v).transpose(), g_center[static_cast<size_t>(p)], y, n,
                       opt.target_to_source_weight, opt.point_to_point_weight);
            }
          }
        }
        for (size_t k = 1; k < accs.size(); ++k) {
          for (Index p = 0; p < P; ++p) {
            accs[0].H[static_cast<size_t>(p)] += accs[k].H[static_cast<size_t>(p)];
            accs[0].g[static_cast<size_t>(p)] += accs[k].g[static_cast<size_t>(p)];
          }
          accs[0].weight += accs[k].weight;
          accs[0].sq_sum += accs[k].sq_sum;
          accs[0].accepted += accs[k].accepted;
        }
        Accumulator& A = accs[0];
        ls.accepted = static_cast<double>(A.accepted) / static_cast<double>(src_samples.size());
        ls.rms = A.accepted > 0 ? std::sqrt(A.sq_sum / static_cast<double>(A.accepted)) : 0.0;
        const double wd = A.weight > 0.0 ? 1.0 / A.weight : 0.0;
        for (Index p = 0; p < P; ++p) {
          A.H[static_cast<size_t>(p)] *= wd;
          A.g[static_cast<size_t>(p)] *= wd;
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
            double sq = 0.0;
            for (const Eigen::Vector4d& z : L.virt[k]) {
              const Eigen::Vector3d zx = z.head<3>();
              sq += ((s.R[a] * zx + s.t[a] * z[3]) - (s.R[b] * zx + s.t[b] * z[3])).squaredNorm();
            }
            e2[k] = sq / static_cast<double>(L.members[a].size() + L.members[b].size());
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
          A.H[a] += wk * Haa;
          A.H[b] += wk * Hbb;
          A.g[a] += wk * ga;
          A.g[b] += wk * gb;
          Hoff[k] = wk * Hab;
        }
        // 4. assemble and solve H dx = -g
        double mean_diag = 0.0;
        for (Index p = 0; p < P; ++p) mean_diag += A.H[static_cast<size_t>(p)].diagonal().sum();
        mean_diag /= static_cast<double>(6 * P);
        const double mu = opt.damping * mean_diag + 1e-300;
        for (Index p = 0; p < P; ++p) A.H[static_cast<size_t>(p)].diagonal().array() += mu;
        Eigen::VectorXd rhs(6 * P);
        for (Index p = 0; p < P; ++p) rhs.segment<6>(6 * p) = -A.g[static_cast<size_t>(p)];
        Eigen::VectorXd dx;
        if (P <= opt.direct_max_patches) {
          trip.clear();
          trip.reserve(static_cast<size_t>(36 * P) + 72 * L.pairs.size());
          for (Index p = 0; p < P; ++p) {
            const Matrix6d& B = A.H[static_cast<size_t>(p)];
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
          dx = block_pcg(A.H, L.pairs, Hoff, rhs, opt.cg_iterations, opt.cg_tolerance);
        }
        move = 0.0;
        for (Index p = 0; p < P; ++p) {
          const size_t q = static_cast<size_t>(p);
          const Eigen::Vector3d w = dx.segment<3>(6 * p), dt = dx.segment<3>(6 * p + 3);
          const double angle = w.norm();
          const Eigen::Matrix3d dR =
              angle > 0.0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
          s.R[q] = dR * s.R[q];
          s.t[q] = dR * (s.t[q] - g_center[q]) + g_center[q] + dt;
          const double patch_len = rigid_level ? diag : radius;
          move = std::max(move, dt.norm() + angle * patch_len);
        }
      }
      ls.iterations = it + 1;
      if (!result.converged) break;
      if (move < opt.tolerance_edges * edge_len) break;
    }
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
    double to_target = 0.0, to_source = 0.0;
    const Index ns_cover = ys.rows(), nt_cover = static_cast<Index>(cover_tgt.size());
#pragma omp parallel for reduction(+ : to_target) schedule(static)
    for (Index i = 0; i < ns_cover; ++i) {
      double d2 = 0.0;
      target_tree.nearest(ys.row(i).transpose(), &d2);
      to_target += std::sqrt(d2);
    }
#pragma omp parallel for reduction(+ : to_source) schedule(static)
    for (Index i = 0; i < nt_cover; ++i) {
      double d2 = 0.0;
      tree.nearest(xt.row(cover_tgt[static_cast<size_t>(i)]).transpose(), &d2);
      to_source += std::sqrt(d2);
    }
    return to_target / static_cast<double>(ns_cover) + to_source / static_cast<double>(nt_cover);
  };

  // The predicted start joins at the first non-rigid level (its rigid levels would fit a
  // single motion to the prediction and discard its articulation).
  int first_soft = -1;
  for (int lev = 0; lev < num_levels && first_soft < 0; ++lev)
    if (!std::isinf(level_radius(lev))) first_soft = lev;

  // blended positions after the previous level (the first level fits its patches to them)
  RowMatrixX3d current = initial != nullptr ? *initial : RowMatrixX3d(xs);
  Level L;
  PatchState s;
  for (int lev = 0; lev < num_levels; ++lev) {
    L = build_level(xs, edges, adjacency, level_radius(lev));
    if (predicted != nullptr && lev == first_soft) {
      result.start_distance = coverage_distance(current);
      result.prediction_distance = coverage_distance(*predicted);
      if (result.prediction_distance <= result.start_distance) {
        current = *predicted;
        result.used_prediction = true;
      }
    }
    RegisterLevelStats ls;
    current = run_level(lev, L, current, s, ls);
    result.levels.push_back(ls);
    if (!result.converged) break;
  }

  result.registered = current;
  result.patch_of_vertex = L.patch;
  result.patch_transforms.resize(L.num_patches, 16);
  for (Index p = 0; p < L.num_patches; ++p) {
    Eigen::Matrix<double, 4, 4, Eigen::RowMajor> T = Eigen::Matrix<double, 4, 4, Eigen::RowMajor>::Identity();
    T.topLeftCorner<3, 3>() = s.R[static_cast<size_t>(p)];
    T.topRightCorner<3, 1>() = s.t[static_cast<size_t>(p)];
    result.patch_transforms.row(p) = Eigen::Map<const Eigen::Matrix<double, 1, 16>>(T.data());
  }
  (void)Vt;
  return result;
}

}  // namespace rigidseg
