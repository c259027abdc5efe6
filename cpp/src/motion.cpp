#include "rigidseg/motion.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rigidseg {

namespace {
Index check_window(const Eigen::Ref<const RowMatrixX3d>& reference,
                   const Eigen::Ref<const RowMatrixX3d>& targets) {
  const Index n = reference.rows();
  if (n == 0) throw std::invalid_argument("reference frame has no vertices");
  if (targets.rows() % n != 0) {
    throw std::invalid_argument("targets must hold m * #V rows: got " +
                                std::to_string(targets.rows()) + " rows for #V = " +
                                std::to_string(n));
  }
  return targets.rows() / n;
}

// Per frame, each pair's union rms squared from moments stored [cluster * m + frame].
RowMatrixXd pair_residual_table(const std::vector<PairMoments>& moments, Index m, Index num_clusters,
                                const Eigen::Ref<const RowMatrixX2i>& pairs);

// Conjugate a relative motion so that its translation is taken about `center`:
// Tr(-c) M Tr(c). Rotation unchanged; t' = R c + t - c.
Eigen::Vector3d local_translation(const Eigen::Matrix4d& M, const Eigen::Vector3d& center) {
  return M.topLeftCorner<3, 3>() * center + M.topRightCorner<3, 1>() - center;
}
}  // namespace

VertexMotions fit_vertex_motions(const Eigen::Ref<const RowMatrixX3d>& reference,
                                 const Eigen::Ref<const RowMatrixX3d>& targets,
                                 const Adjacency& rings) {
  return fit_vertex_motions(reference, targets, rings, std::vector<char>(static_cast<size_t>(reference.rows()), 1));
}

VertexMotions fit_vertex_motions(const Eigen::Ref<const RowMatrixX3d>& reference,
                                 const Eigen::Ref<const RowMatrixX3d>& targets,
                                 const Adjacency& rings, const std::vector<char>& fit) {
  const Index n = reference.rows();
  const Index m = check_window(reference, targets);
  if (rings.num_vertices() != n) {
    throw std::invalid_argument("one-ring adjacency has " + std::to_string(rings.num_vertices()) +
                                " vertices, the frame has " + std::to_string(n));
  }
  if (static_cast<Index>(fit.size()) != n) {
    throw std::invalid_argument("the mask of vertices to fit has " + std::to_string(fit.size()) +
                                " entries, the frame has " + std::to_string(n) + " vertices");
  }
  VertexMotions out;
  out.num_vertices = n;
  out.num_frames = m;
  out.transforms.assign(static_cast<size_t>(n * m), Eigen::Matrix4d::Identity());
  out.rms.assign(static_cast<size_t>(n * m), 0.0);
#pragma omp parallel for schedule(static)
  for (Index v = 0; v < n; ++v) {
    if (!fit[static_cast<size_t>(v)]) continue;
    const Eigen::Vector3d origin = reference.row(v).transpose();
    for (Index f = 0; f < m; ++f) {
      const Index base = f * n;
      PairMoments mom;
      mom.add(Eigen::Vector3d::Zero(), targets.row(base + v).transpose() - origin);
      for (Index k = rings.offsets[v]; k < rings.offsets[v + 1]; ++k) {
        const Index u = rings.neighbors[k];
        mom.add(reference.row(u).transpose() - origin, targets.row(base + u).transpose() - origin);
      }
      const RigidFit fit = fit_rigid(mom, origin);
      out.transforms[f * n + v] = fit.transform;
      out.rms[f * n + v] = fit.rms;
    }
  }
  return out;
}

Eigen::VectorXd window_edge_distances(const Eigen::Ref<const RowMatrixX3d>& reference,
                                      const Eigen::Ref<const RowMatrixX3d>& targets, const Adjacency& rings,
                                      const Eigen::Ref<const RowMatrixX2i>& edges,
                                      const DistanceOptions& options) {
  const Index n = reference.rows();
  std::vector<char> ends(static_cast<size_t>(n), 0);
  for (Index e = 0; e < edges.rows(); ++e) {
    for (int s = 0; s < 2; ++s) {
      const Index v = edges(e, s);
      if (v < 0 || v >= n) {
        throw std::invalid_argument("edge " + std::to_string(e) + " has a vertex index out of range [0, " +
                                    std::to_string(n) + ")");
      }
      ends[static_cast<size_t>(v)] = 1;
    }
  }
  const VertexMotions motions = fit_vertex_motions(reference, targets, rings, ends);
  return edge_motion_distances(reference, targets, motions, edges, options);
}

double transform_distance_sq(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b,
                             const Eigen::Vector3d& center, const DistanceOptions& options) {
  Eigen::Matrix4d rel = rigid_inverse(a) * b;
  if (options.local_frame) {
    rel.topRightCorner<3, 1>() = local_translation(rel, center);
  }
  const double inv_unit = 1.0 / options.length_unit;
  switch (options.kind) {
    case DistanceKind::Log: {
      Vector6d xi = se3_log(rel);
      xi.tail<3>() *= inv_unit;
      return xi.squaredNorm();
    }
    case DistanceKind::Frobenius:
    case DistanceKind::Residual: {
      const double rot = (rel.topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).squaredNorm();
      return rot + (rel.topRightCorner<3, 1>() * inv_unit).squaredNorm();
    }
  }
  return 0.0;
}

Eigen::VectorXd edge_motion_distances(const Eigen::Ref<const RowMatrixX3d>& reference,
                                      const Eigen::Ref<const RowMatrixX3d>& targets,
                                      const VertexMotions& motions,
                                      const Eigen::Ref<const RowMatrixX2i>& edges,
                                      const DistanceOptions& options) {
  const Index n = reference.rows();
  const Index m = check_window(reference, targets);
  if (motions.num_vertices != n || motions.num_frames != m) {
    throw std::invalid_argument("vertex motions do not match the window's size");
  }
  if (!(options.length_unit > 0.0) || !std::isfinite(options.length_unit)) {
    throw std::invalid_argument("length_unit must be positive and finite");
  }
  const Index num_edges = edges.rows();
  for (Index e = 0; e < num_edges; ++e) {
    if (edges(e, 0) < 0 || edges(e, 0) >= n || edges(e, 1) < 0 || edges(e, 1) >= n) {
      throw std::invalid_argument("edge " + std::to_string(e) + " has a vertex index out of range [0, " +
                                  std::to_string(n) + ")");
    }
  }
  Eigen::VectorXd d = Eigen::VectorXd::Zero(num_edges);
  const double inv_unit_sq = 1.0 / (options.length_unit * options.length_unit);
#pragma omp parallel for schedule(static)
  for (Index e = 0; e < num_edges; ++e) {
    const Index i = edges(e, 0), j = edges(e, 1);
    const Eigen::Vector3d pi = reference.row(i).transpose(), pj = reference.row(j).transpose();
    const Eigen::Vector3d center = 0.5 * (pi + pj);
    double sum = 0.0;
    for (Index f = 0; f < m; ++f) {
      const Eigen::Matrix4d& Ti = motions.transforms[f * n + i];
      const Eigen::Matrix4d& Tj = motions.transforms[f * n + j];
      if (options.kind == DistanceKind::Residual) {
        // How far each vertex lands from its true position when moved by the other's
        // motion: zero iff both motions agree on both points.
        const Eigen::Vector3d qi = targets.row(f * n + i).transpose();
        const Eigen::Vector3d qj = targets.row(f * n + j).transpose();
        const Eigen::Vector3d ri = Tj.topLeftCorner<3, 3>() * pi + Tj.topRightCorner<3, 1>() - qi;
        const Eigen::Vector3d rj = Ti.topLeftCorner<3, 3>() * pj + Ti.topRightCorner<3, 1>() - qj;
        sum += 0.5 * (ri.squaredNorm() + rj.squaredNorm()) * inv_unit_sq;
      } else {
        sum += transform_distance_sq(Ti, Tj, center, options);
      }
    }
    d[e] = sum;
  }
  return d;
}

std::vector<PairMoments> cluster_moments(const Eigen::Ref<const RowMatrixX3d>& reference,
                                         const Eigen::Ref<const RowMatrixX3d>& targets,
                                         const Eigen::Ref<const VectorXi>& labels,
                                         Index num_clusters) {
  const Index n = reference.rows();
  const Index m = check_window(reference, targets);
  if (labels.size() != n) {
    throw std::invalid_argument("labels has " + std::to_string(labels.size()) +
                                " entries, the frame has " + std::to_string(n) + " vertices");
  }
  if (num_clusters < 0) throw std::invalid_argument("num_clusters must be >= 0");
  for (Index v = 0; v < n; ++v) {
    if (labels[v] >= num_clusters) {
      throw std::invalid_argument("label " + std::to_string(labels[v]) + " at vertex " +
                                  std::to_string(v) + " must be < num_clusters = " +
                                  std::to_string(num_clusters));
    }
  }
  std::vector<PairMoments> moments(static_cast<size_t>(num_clusters * m));
  // One origin for all clusters keeps the moments additive (the union of two clusters
  // is the sum of their moments) and well conditioned.
  const Eigen::Vector3d origin = reference.colwise().mean().transpose();
  // Serial on purpose: one pass is about a millisecond at 15k vertices, less than what
  // waking an OpenMP team costs on a busy 2-core machine (measured: 10x slower).
  // Vertex by vertex, each cluster's frames in turn: every sum still runs over the
  // vertices in order. The source sums are the same in every frame: once per cluster.
  std::vector<PairMoments> source(static_cast<size_t>(num_clusters));
  for (Index v = 0; v < n; ++v) {
    const Index c = labels[v];
    if (c < 0) continue;
    const Eigen::Vector3d p = reference.row(v).transpose() - origin;
    source[static_cast<size_t>(c)].add_source(p);
    PairMoments* frames = &moments[static_cast<size_t>(c * m)];
    for (Index f = 0; f < m; ++f) frames[f].add_target(p, targets.row(f * n + v).transpose() - origin);
  }
  for (Index c = 0; c < num_clusters; ++c)
    for (Index f = 0; f < m; ++f) moments[c * m + f].take_source(source[static_cast<size_t>(c)]);
  return moments;
}

ClusterMotions fit_cluster_motions(const Eigen::Ref<const RowMatrixX3d>& reference,
                                   const Eigen::Ref<const RowMatrixX3d>& targets,
                                   const Eigen::Ref<const VectorXi>& labels,
                                   Index num_clusters) {
  const Index n = reference.rows();
  const Index m = check_window(reference, targets);
  ClusterMotions out;
  out.num_clusters = num_clusters;
  out.num_frames = m;
  const size_t cm = static_cast<size_t>(num_clusters * m);
  out.moments = cluster_moments(reference, targets, labels, num_clusters);
  out.transforms.assign(cm, Eigen::Matrix4d::Identity());
  out.rms.assign(cm, 0.0);
  out.mean_residual.assign(cm, 0.0);
  const Eigen::Vector3d origin = reference.colwise().mean().transpose();
  for (Index f = 0; f < m; ++f) {
    for (Index c = 0; c < num_clusters; ++c) {
      const RigidFit fit = fit_rigid(out.moments[c * m + f], origin);
      out.transforms[c * m + f] = fit.transform;
    }
    std::vector<double> sum_sq(static_cast<size_t>(num_clusters), 0.0);
    std::vector<double> sum_abs(static_cast<size_t>(num_clusters), 0.0);
    for (Index v = 0; v < n; ++v) {
      const Index c = labels[v];
      if (c < 0) continue;
      const Eigen::Matrix4d& T = out.transforms[c * m + f];
      const Eigen::Vector3d r = T.topLeftCorner<3, 3>() * reference.row(v).transpose() +
                                T.topRightCorner<3, 1>() - targets.row(f * n + v).transpose();
      const double r2 = r.squaredNorm();
      sum_sq[c] += r2;
      sum_abs[c] += std::sqrt(r2);
    }
    for (Index c = 0; c < num_clusters; ++c) {
      const double cnt = out.moments[c * m + f].count;
      if (cnt > 0) {
        out.rms[c * m + f] = std::sqrt(sum_sq[c] / cnt);
        out.mean_residual[c * m + f] = sum_abs[c] / cnt;
      }
    }
  }
  return out;
}

double union_rms(const PairMoments& a, const PairMoments& b) {
  PairMoments u = a;
  u += b;
  return fit_rigid(u).rms;
}

namespace {
RowMatrixXd pair_residual_table(const std::vector<PairMoments>& moments, Index m, Index num_clusters,
                                const Eigen::Ref<const RowMatrixX2i>& pairs) {
  for (Index p = 0; p < pairs.rows(); ++p) {
    if (pairs(p, 0) < 0 || pairs(p, 0) >= num_clusters || pairs(p, 1) < 0 || pairs(p, 1) >= num_clusters) {
      throw std::invalid_argument("cluster pair " + std::to_string(p) + " is out of range [0, " +
                                  std::to_string(num_clusters) + ")");
    }
  }
  RowMatrixXd out(m, pairs.rows());
  for (Index f = 0; f < m; ++f) {
    for (Index p = 0; p < pairs.rows(); ++p) {
      const double rms = union_rms(moments[pairs(p, 0) * m + f], moments[pairs(p, 1) * m + f]);
      out(f, p) = rms * rms;
    }
  }
  return out;
}
}  // namespace

Eigen::VectorXd cluster_pair_distances(const ClusterMotions& motions,
                                       const Eigen::Ref<const RowMatrixX2i>& pairs,
                                       const Eigen::Ref<const RowMatrixX3d>& centers,
                                       const DistanceOptions& options) {
  if (centers.rows() != pairs.rows()) {
    throw std::invalid_argument("centers must have one row per pair");
  }
  const Index m = motions.num_frames;
  Eigen::VectorXd d = Eigen::VectorXd::Zero(pairs.rows());
  for (Index p = 0; p < pairs.rows(); ++p) {
    const Index a = pairs(p, 0), b = pairs(p, 1);
    if (a < 0 || a >= motions.num_clusters || b < 0 || b >= motions.num_clusters) {
      throw std::invalid_argument("cluster pair " + std::to_string(p) + " is out of range [0, " +
                                  std::to_string(motions.num_clusters) + ")");
    }
    double sum = 0.0;
    for (Index f = 0; f < m; ++f) {
      if (options.kind == DistanceKind::Residual) {
        // The union's own rigid fit: how far the two clusters are from moving as one.
        const double rms = union_rms(motions.moments[a * m + f], motions.moments[b * m + f]) / options.length_unit;
        sum += rms * rms;
      } else {
        sum += transform_distance_sq(motions.transforms[a * m + f], motions.transforms[b * m + f],
                                     centers.row(p).transpose(), options);
      }
    }
    d[p] = sum;
  }
  return d;
}

RowMatrixXd cluster_pair_residuals(const Eigen::Ref<const RowMatrixX3d>& reference,
                                   const Eigen::Ref<const RowMatrixX3d>& targets,
                                   const Eigen::Ref<const VectorXi>& labels,
                                   Index num_clusters,
                                   const Eigen::Ref<const RowMatrixX2i>& pairs) {
  return pair_residual_table(cluster_moments(reference, targets, labels, num_clusters),
                             check_window(reference, targets), num_clusters, pairs);
}

namespace {
// Each cluster's window motions (fit_cluster_motions' fits), and a vertex's squared error
// under one of them summed over the frames.
struct WindowClusterFits {
  const Eigen::Ref<const RowMatrixX3d>& reference;
  const Eigen::Ref<const RowMatrixX3d>& targets;
  Index n, m;
  std::vector<Eigen::Matrix4d> transforms;  // [c * m + f]

  WindowClusterFits(const Eigen::Ref<const RowMatrixX3d>& ref, const Eigen::Ref<const RowMatrixX3d>& tgt,
                    const Eigen::Ref<const VectorXi>& labels, Index num_clusters)
      : reference(ref), targets(tgt), n(ref.rows()), m(check_window(ref, tgt)) {
    const std::vector<PairMoments> moments = cluster_moments(ref, tgt, labels, num_clusters);
    const Eigen::Vector3d origin = ref.colwise().mean().transpose();  // cluster_moments' origin
    transforms.resize(moments.size());
    for (size_t i = 0; i < moments.size(); ++i) transforms[i] = fit_rigid(moments[i], origin).transform;
  }

  double cost(Index v, Index c) const {
    const Eigen::Vector3d x = reference.row(v).transpose();
    double sum = 0.0;
    for (Index f = 0; f < m; ++f) {
      const Eigen::Matrix4d& T = transforms[static_cast<size_t>(c * m + f)];
      sum += (T.topLeftCorner<3, 3>() * x + T.topRightCorner<3, 1>() - targets.row(f * n + v).transpose())
                 .squaredNorm();
    }
    return sum;
  }
};
}  // namespace

Eigen::VectorXd vertex_cluster_costs(const Eigen::Ref<const RowMatrixX3d>& reference,
                                     const Eigen::Ref<const RowMatrixX3d>& targets,
                                     const Eigen::Ref<const VectorXi>& labels, Index num_clusters,
                                     const Eigen::Ref<const VectorXi>& vertices,
                                     const Eigen::Ref<const VectorXi>& clusters) {
  const Index n = reference.rows();
  const WindowClusterFits fits(reference, targets, labels, num_clusters);
  if (vertices.size() != clusters.size()) {
    throw std::invalid_argument("vertices and clusters must have one entry per pair");
  }
  for (Index p = 0; p < vertices.size(); ++p) {
    if (vertices[p] < 0 || vertices[p] >= n || clusters[p] < 0 || clusters[p] >= num_clusters) {
      throw std::invalid_argument("pair " + std::to_string(p) + " (vertex " + std::to_string(vertices[p]) +
                                  ", cluster " + std::to_string(clusters[p]) + ") is out of range");
    }
  }
  Eigen::VectorXd out(vertices.size());
  for (Index p = 0; p < vertices.size(); ++p) out[p] = fits.cost(vertices[p], clusters[p]);
  return out;
}

RowMatrixX2i boundary_moves(const Eigen::Ref<const RowMatrixX3d>& reference,
                            const Eigen::Ref<const RowMatrixX3d>& targets, const Eigen::Ref<const VectorXi>& labels,
                            Index num_clusters, const Eigen::Ref<const RowMatrixX2i>& edges, double factor,
                            double min_gain) {
  const Index n = reference.rows();
  const WindowClusterFits fits(reference, targets, labels, num_clusters);
  // candidates: each vertex of an edge between two clusters, with the cluster across it
  std::vector<std::vector<Index>> across(static_cast<size_t>(n));
  for (Index e = 0; e < edges.rows(); ++e) {
    const Index a = edges(e, 0), b = edges(e, 1);
    if (a < 0 || a >= n || b < 0 || b >= n) {
      throw std::invalid_argument("edge " + std::to_string(e) + " has a vertex index out of range [0, " +
                                  std::to_string(n) + ")");
    }
    const Index la = labels[a], lb = labels[b];
    if (la < 0 || lb < 0 || la == lb) continue;
    across[static_cast<size_t>(a)].push_back(lb);
    across[static_cast<size_t>(b)].push_back(la);
  }
  std::vector<Index> moved_vertex, moved_to;
  for (Index v = 0; v < n; ++v) {
    std::vector<Index>& cand = across[static_cast<size_t>(v)];
    if (cand.empty()) continue;
    std::sort(cand.begin(), cand.end());
    cand.erase(std::unique(cand.begin(), cand.end()), cand.end());
    const double own = fits.cost(v, labels[v]);
    Index best = -1;
    double best_cost = 0.0;
    for (const Index c : cand) {  // ascending: an equal cost keeps the lower cluster
      const double other = fits.cost(v, c);
      if (!(other < factor * own) || !((own - other) > min_gain)) continue;
      if (best < 0 || other < best_cost) {
        best = c;
        best_cost = other;
      }
    }
    if (best >= 0) {
      moved_vertex.push_back(v);
      moved_to.push_back(best);
    }
  }
  RowMatrixX2i out(static_cast<Index>(moved_vertex.size()), 2);
  for (size_t i = 0; i < moved_vertex.size(); ++i) out.row(static_cast<Index>(i)) << moved_vertex[i], moved_to[i];
  return out;
}

MergingClusterMoments::MergingClusterMoments(const Eigen::Ref<const RowMatrixX3d>& reference,
                                             const Eigen::Ref<const RowMatrixX3d>& targets,
                                             const Eigen::Ref<const VectorXi>& labels, Index num_clusters)
    : moments_(cluster_moments(reference, targets, labels, num_clusters)) {
  reference_ = reference;
  targets_ = targets;
  n_ = reference.rows();
  m_ = check_window(reference, targets);
  origin_ = reference.colwise().mean().transpose();  // cluster_moments' origin
  members_.assign(static_cast<size_t>(num_clusters), {});
  for (Index v = 0; v < n_; ++v)
    if (labels[v] >= 0) members_[static_cast<size_t>(labels[v])].push_back(v);
}

void MergingClusterMoments::check_slot(Index c) const {
  if (c < 0 || c >= static_cast<Index>(members_.size())) {
    throw std::invalid_argument("cluster slot " + std::to_string(c) + " is out of range [0, " +
                                std::to_string(members_.size()) + ")");
  }
}

void MergingClusterMoments::sum_into(const std::vector<Index>& vertices, PairMoments* frames) const {
  PairMoments source;
  for (Index f = 0; f < m_; ++f) frames[f] = PairMoments{};
  for (const Index v : vertices) {
    const Eigen::Vector3d p = reference_.row(v).transpose() - origin_;
    source.add_source(p);
    for (Index f = 0; f < m_; ++f) frames[f].add_target(p, targets_.row(f * n_ + v).transpose() - origin_);
  }
  for (Index f = 0; f < m_; ++f) frames[f].take_source(source);
}

void MergingClusterMoments::merge(Index keep, Index gone) {
  check_slot(keep);
  check_slot(gone);
  if (keep == gone) throw std::invalid_argument("a cluster slot cannot merge with itself");
  std::vector<Index>& a = members_[static_cast<size_t>(keep)];
  std::vector<Index>& b = members_[static_cast<size_t>(gone)];
  std::vector<Index> both(a.size() + b.size());
  std::merge(a.begin(), a.end(), b.begin(), b.end(), both.begin());
  a.swap(both);
  b.clear();
  sum_into(a, &moments_[static_cast<size_t>(keep * m_)]);  // in vertex order, as a fresh pass sums them
  for (Index f = 0; f < m_; ++f) moments_[gone * m_ + f] = PairMoments{};
}

RowMatrixXd MergingClusterMoments::pair_residuals(const Eigen::Ref<const RowMatrixX2i>& pairs) const {
  return pair_residual_table(moments_, m_, static_cast<Index>(members_.size()), pairs);
}

Eigen::Vector2d MergingClusterMoments::side_costs(Index a, Index b) const {
  check_slot(a);
  check_slot(b);
  Eigen::Vector2d out = Eigen::Vector2d::Zero();
  for (Index f = 0; f < m_; ++f) {
    const PairMoments& ma = moments_[a * m_ + f];
    const PairMoments& mb = moments_[b * m_ + f];
    PairMoments u = ma;
    u += mb;
    const Eigen::Matrix4d T = fit_rigid(u).transform;  // on points about origin_, as the moments
    out[0] += moments_cost(ma, T);
    out[1] += moments_cost(mb, T);
  }
  return out;
}

Eigen::VectorXd MergingClusterMoments::group_residual(const std::vector<Index>& group) const {
  std::vector<Index> all;
  for (const Index c : group) {
    check_slot(c);
    const std::vector<Index>& more = members_[static_cast<size_t>(c)];
    std::vector<Index> next(all.size() + more.size());
    std::merge(all.begin(), all.end(), more.begin(), more.end(), next.begin());
    all.swap(next);
  }
  Eigen::VectorXd out(m_);
  std::vector<PairMoments> frames(static_cast<size_t>(m_));
  sum_into(all, frames.data());
  for (Index f = 0; f < m_; ++f) {
    const PairMoments& mom = frames[static_cast<size_t>(f)];
    const double rms = union_rms(mom, mom);
    out[f] = rms * rms;
  }
  return out;
}

}  // namespace rigidseg
