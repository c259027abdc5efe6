// Rigid cluster motions fitted onto a frame's surface (see surface_fit.hpp).
#include "rigidseg/surface_fit.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace rigidseg {

namespace {

using Rot9 = Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor>;

Eigen::Matrix3d rotation_of(const Eigen::Ref<const Rot9>& r, Index c) {
  Eigen::Matrix3d R;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) R(a, b) = r(c, 3 * a + b);
  return R;
}

void check_points(const Eigen::Ref<const RowMatrixX3d>& points, const Eigen::Ref<const RowMatrixX3d>& normals,
                  const Eigen::Ref<const RowMatrixX3d>& tracked, const char* where) {
  if (normals.rows() != points.rows())
    throw std::invalid_argument(std::string(where) + ": normals must have one row per point");
  if (tracked.rows() != 0 && tracked.rows() != points.rows())
    throw std::invalid_argument(std::string(where) + ": tracked must have 0 rows or one per point");
}

// The weight matrix M = n n^T + w_t (I - n n^T) of a residual against normal n.
Eigen::Matrix3d residual_metric(const Eigen::Vector3d& n, double tangential) {
  return tangential * Eigen::Matrix3d::Identity() + (1.0 - tangential) * n * n.transpose();
}

}  // namespace

SurfaceTarget::SurfaceTarget(const Eigen::Ref<const RowMatrixX3d>& vertices,
                             const Eigen::Ref<const RowMatrixX3d>& normals_)
    : tree(vertices), normals(normals_) {
  if (normals.rows() != vertices.rows())
    throw std::invalid_argument("SurfaceTarget: normals must have one row per vertex");
}

void fit_surface_motions(const Eigen::Ref<const RowMatrixX3d>& points,
                         const Eigen::Ref<const RowMatrixX3d>& normals, const Eigen::Ref<const VectorXi>& labels,
                         const SurfaceTarget& target, const Eigen::Ref<const RowMatrixX3d>& tracked,
                         Eigen::Ref<Rot9> rotations, Eigen::Ref<RowMatrixX3d> translations,
                         const SurfaceFitOptions& options) {
  check_points(points, normals, tracked, "fit_surface_motions");
  if (labels.size() != points.rows())
    throw std::invalid_argument("fit_surface_motions: labels must have one entry per point");
  const Index K = rotations.rows();
  if (translations.rows() != K)
    throw std::invalid_argument("fit_surface_motions: rotations and translations differ in length");
  if (labels.size() && labels.maxCoeff() >= K)
    throw std::invalid_argument("fit_surface_motions: a label is >= the number of motions");
  std::vector<Index> idx;
  for (Index i = 0; i < labels.size(); ++i)
    if (labels[i] >= 0) idx.push_back(i);
  const Index m = static_cast<Index>(idx.size());
  const bool use_tracked = tracked.rows() != 0 && options.tracked_weight > 0.0;
  const double wp = use_tracked ? options.tracked_weight : 0.0;
  std::vector<Eigen::Matrix3d> R(K);
  std::vector<Eigen::Vector3d> t(K);
  for (Index c = 0; c < K; ++c) {
    R[c] = rotation_of(rotations, c);
    t[c] = translations.row(c).transpose();
  }
  RowMatrixX3d moved(m, 3);
  VectorXi nearest;
  Eigen::VectorXd dist_sq;
  // the queries' spatial order, once: each cluster moves rigidly, so points close on the
  // reference stay close in every iteration (the order speeds the queries, nothing else)
  RowMatrixX3d rest(m, 3);
  for (Index j = 0; j < m; ++j) rest.row(j) = points.row(idx[static_cast<size_t>(j)]);
  const std::vector<Index> order = spatial_order(rest);
  for (int it = 0; it < options.iterations; ++it) {
#pragma omp parallel for schedule(static)
    for (Index j = 0; j < m; ++j) {
      const Index i = idx[j], c = labels[i];
      moved.row(j) = (R[c] * points.row(i).transpose() + t[c]).transpose();
    }
    target.tree.nearest(moved, order, nearest, dist_sq);
    // per-cluster median distance of the normal-compatible pairs (the rejection scale)
    std::vector<char> compatible(m, 0);
#pragma omp parallel for schedule(static)
    for (Index j = 0; j < m; ++j) {
      const Index i = idx[j], c = labels[i];
      const Eigen::Vector3d nt = target.normals.row(nearest[j]).transpose();
      compatible[j] = (R[c] * normals.row(i).transpose()).dot(nt) >= options.normal_cos;
    }
    std::vector<std::vector<double>> dists(K);
    for (Index j = 0; j < m; ++j)
      if (compatible[j]) dists[labels[idx[j]]].push_back(dist_sq[j]);
    std::vector<double> limit(K, 0.0);
    for (Index c = 0; c < K; ++c) {
      auto& d = dists[c];
      if (d.empty()) continue;
      std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
      limit[c] = options.reject_factor * options.reject_factor * d[d.size() / 2];  // squared
    }
    // normal equations per cluster, accumulated per thread then summed (deterministic:
    // each thread's share is fixed by the static schedule and the sum runs in thread order)
    using Mat6 = Eigen::Matrix<double, 6, 6>;
    using Vec6 = Eigen::Matrix<double, 6, 1>;
    int threads = 1;
#ifdef _OPENMP
    threads = omp_get_max_threads();
#endif
    std::vector<std::vector<Mat6>> A_t(threads, std::vector<Mat6>(K, Mat6::Zero()));
    std::vector<std::vector<Vec6>> b_t(threads, std::vector<Vec6>(K, Vec6::Zero()));
    std::vector<std::vector<Index>> accepted_t(threads, std::vector<Index>(K, 0));
#pragma omp parallel num_threads(threads)
    {
      int me = 0;
#ifdef _OPENMP
      me = omp_get_thread_num();
#endif
      auto& A = A_t[me];
      auto& b = b_t[me];
      auto& accepted = accepted_t[me];
#pragma omp for schedule(static)
      for (Index j = 0; j < m; ++j) {
        const Index i = idx[j], c = labels[i];
        const Eigen::Vector3d y = moved.row(j).transpose();
        Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
        Eigen::Vector3d g = Eigen::Vector3d::Zero();  // M r (weighted residual)
        if (compatible[j] && dist_sq[j] <= limit[c]) {
          const Eigen::Vector3d nt = target.normals.row(nearest[j]).transpose();
          const Eigen::Matrix3d Ms = residual_metric(nt, options.tangential_weight);
          M += Ms;
          g += Ms * (y - target.tree.points().row(nearest[j]).transpose());
          ++accepted[c];
        }
        if (wp > 0.0) {
          M += wp * Eigen::Matrix3d::Identity();
          g += wp * (y - tracked.row(i).transpose());
        }
        // y' = y + w x y + u: Jacobian [-[y]x, I]
        Eigen::Matrix<double, 3, 6> J;
        J << 0, y.z(), -y.y(), 1, 0, 0,
            -y.z(), 0, y.x(), 0, 1, 0,
            y.y(), -y.x(), 0, 0, 0, 1;
        const Eigen::Matrix<double, 6, 3> JtM = J.transpose() * M;
        A[c] += JtM * J;
        b[c] -= J.transpose() * g;
      }
    }
    std::vector<Mat6> A(K, Mat6::Zero());
    std::vector<Vec6> b(K, Vec6::Zero());
    std::vector<Index> accepted(K, 0);
    for (int th = 0; th < threads; ++th)
      for (Index c = 0; c < K; ++c) {
        A[c] += A_t[th][c];
        b[c] += b_t[th][c];
        accepted[c] += accepted_t[th][c];
      }
    for (Index c = 0; c < K; ++c) {
      if (accepted[c] < 6) continue;
      const double ridge = 1e-9 * std::max(A[c].trace(), 1e-300);
      const Eigen::Matrix<double, 6, 1> x = (A[c] + ridge * Eigen::Matrix<double, 6, 6>::Identity()).ldlt().solve(b[c]);
      if (!x.allFinite()) continue;
      const Eigen::Vector3d w = x.head<3>();
      const double angle = w.norm();
      const Eigen::Matrix3d dR =
          angle > 0.0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
      R[c] = dR * R[c];
      t[c] = dR * t[c] + x.tail<3>();
    }
  }
  for (Index c = 0; c < K; ++c) {
    for (int a = 0; a < 3; ++a)
      for (int bb = 0; bb < 3; ++bb) rotations(c, 3 * a + bb) = R[c](a, bb);
    translations.row(c) = t[c].transpose();
  }
}

Eigen::VectorXd surface_costs(const Eigen::Ref<const RowMatrixX3d>& points,
                              const Eigen::Ref<const RowMatrixX3d>& normals, const Eigen::Ref<const VectorXi>& vertex,
                              const Eigen::Ref<const VectorXi>& cluster, const SurfaceTarget& target,
                              const Eigen::Ref<const RowMatrixX3d>& tracked,
                              const Eigen::Ref<const Rot9>& rotations,
                              const Eigen::Ref<const RowMatrixX3d>& translations, const SurfaceFitOptions& options) {
  check_points(points, normals, tracked, "surface_costs");
  if (vertex.size() != cluster.size())
    throw std::invalid_argument("surface_costs: vertex and cluster differ in length");
  const Index K = rotations.rows(), n = points.rows(), m = vertex.size();
  if (translations.rows() != K)
    throw std::invalid_argument("surface_costs: rotations and translations differ in length");
  if (m && (vertex.minCoeff() < 0 || vertex.maxCoeff() >= n))
    throw std::invalid_argument("surface_costs: a vertex index is out of range");
  if (m && (cluster.minCoeff() < 0 || cluster.maxCoeff() >= K))
    throw std::invalid_argument("surface_costs: a cluster index is out of range");
  std::vector<Eigen::Matrix3d> R(K);
  for (Index c = 0; c < K; ++c) R[c] = rotation_of(rotations, c);
  RowMatrixX3d moved(m, 3);
#pragma omp parallel for schedule(static)
  for (Index j = 0; j < m; ++j)
    moved.row(j) = (R[cluster[j]] * points.row(vertex[j]).transpose() + translations.row(cluster[j]).transpose())
                       .transpose();
  VectorXi nearest;
  Eigen::VectorXd dist_sq;
  target.tree.nearest(moved, nearest, dist_sq);
  const bool use_tracked = tracked.rows() != 0 && options.tracked_weight > 0.0;
  Eigen::VectorXd cost(m);
#pragma omp parallel for schedule(static)
  for (Index j = 0; j < m; ++j) {
    const Eigen::Vector3d nt = target.normals.row(nearest[j]).transpose();
    const Eigen::Vector3d y = moved.row(j).transpose();
    if ((R[cluster[j]] * normals.row(vertex[j]).transpose()).dot(nt) < options.normal_cos) {
      cost[j] = options.mismatch_cost;
      continue;
    }
    const Eigen::Vector3d r = y - target.tree.points().row(nearest[j]).transpose();
    double c = r.dot(residual_metric(nt, options.tangential_weight) * r);
    if (use_tracked) c += options.tracked_weight * (y - tracked.row(vertex[j]).transpose()).squaredNorm();
    cost[j] = std::min(c, options.mismatch_cost);
  }
  return cost;
}

}  // namespace rigidseg
