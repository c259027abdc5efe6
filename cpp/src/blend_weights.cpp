#include "rigidseg/blend_weights.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <numeric>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace rigidseg {

namespace {

// A vertex's candidate bones number at most a few dozen: matrices of up to kSmall rows
// live on the stack, so the per-vertex solves allocate nothing.
constexpr int kSmall = 16;
template <int Cap>
using SmallMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, Cap, Cap>;
template <int Cap>
using SmallVector = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, Cap, 1>;
template <int Cap>
using SmallIndices = Eigen::Matrix<Index, Eigen::Dynamic, 1, Eigen::ColMajor, Cap, 1>;

template <int Cap>
SmallVector<Cap> nnls_on(const SmallMatrix<Cap>& gram, const SmallVector<Cap>& rhs) {
  const Index c = rhs.size();
  SmallVector<Cap> w = SmallVector<Cap>::Zero(c);
  using Flags = Eigen::Array<bool, Eigen::Dynamic, 1, Eigen::ColMajor, Cap, 1>;
  Flags active = Flags::Constant(c, false);  // the passive set P of the literature: free weights
  const double tol = 1e-12 * std::max(1.0, rhs.cwiseAbs().maxCoeff());
  SmallIndices<Cap> p(c);
  SmallMatrix<Cap> g(c, c);
  SmallVector<Cap> h(c), x(c), grad(c);
  Eigen::LDLT<SmallMatrix<Cap>> ldlt(c);
  auto solve_on = [&](SmallVector<Cap>& s) {
    Index m = 0;
    for (Index i = 0; i < c; ++i)
      if (active[i]) p(m++) = i;
    g.resize(m, m);
    h.resize(m);
    for (Index a = 0; a < m; ++a) {
      h(a) = rhs(p(a));
      for (Index b = 0; b < m; ++b) g(a, b) = gram(p(a), p(b));
    }
    ldlt.compute(g);
    x = ldlt.solve(h);
    s.setZero(c);
    for (Index a = 0; a < m; ++a) s(p(a)) = x(a);
  };
  SmallVector<Cap> s(c);
  for (Index outer = 0; outer < 3 * c + 3; ++outer) {
    grad.noalias() = rhs - gram * w;
    Index best = -1;
    for (Index i = 0; i < c; ++i)
      if (!active[i] && grad(i) > tol && (best < 0 || grad(i) > grad(best))) best = i;
    if (best < 0) break;
    active[best] = true;
    for (Index inner = 0; inner < 3 * c + 3; ++inner) {
      solve_on(s);
      double alpha = 1.0;
      bool feasible = true;
      for (Index i = 0; i < c; ++i)
        if (active[i] && s(i) <= 0.0) {
          feasible = false;
          const double d = w(i) - s(i);
          if (d > 0) alpha = std::min(alpha, w(i) / d);
        }
      if (feasible) break;
      w += alpha * (s - w);
      for (Index i = 0; i < c; ++i)
        if (active[i] && w(i) <= tol) {
          active[i] = false;
          w(i) = 0.0;
        }
    }
    for (Index i = 0; i < c; ++i) s(i) = active[i] ? std::max(0.0, s(i)) : 0.0;
    w = s;
  }
  return w;
}

}  // namespace

Eigen::VectorXd nnls_normal(const Eigen::MatrixXd& gram, const Eigen::VectorXd& rhs) {
  return nnls_on<Eigen::Dynamic>(gram, rhs);
}

namespace {

// Weights from the normal equations of one vertex over its candidates: the sum-to-one
// penalty, then the non-negative solve.
template <int Cap>
SmallVector<Cap> penalized_weights(SmallMatrix<Cap> gram, SmallVector<Cap> rhs) {
  const Index c = rhs.size();
  const double scale = 1e6 * std::max(gram.trace() / static_cast<double>(c), 1e-300);  // (1e3 rms norm)^2
  gram.array() += scale;
  rhs.array() += scale;
  return nnls_on<Cap>(gram, rhs);
}

// Per pair of bones (a, b) that are candidates of one vertex together, the motions'
// products summed over the frames: G_ab(p) = p.(RR p) + p.(Rt_ab + Rt_ba) + tt.
struct BonePairSums {
  Index K = 0;
  std::vector<int> slot;             // [a * K + b]: index into the sums, -1 if not needed
  std::vector<Eigen::Matrix3d> rr;   // sum_f R_fa^T R_fb
  std::vector<Eigen::Vector3d> rt;   // sum_f R_fa^T t_fb
  std::vector<double> tt;            // sum_f t_fa . t_fb

  double gram(Index a, Index b, const Eigen::Vector3d& p) const {
    const int ab = slot[static_cast<size_t>(a * K + b)], ba = slot[static_cast<size_t>(b * K + a)];
    return p.dot(rr[static_cast<size_t>(ab)] * p) + p.dot(rt[static_cast<size_t>(ab)] + rt[static_cast<size_t>(ba)]) +
           tt[static_cast<size_t>(ab)];
  }
};

BonePairSums bone_pair_sums(const Eigen::Ref<const RowMatrixXd>& rotations,
                            const Eigen::Ref<const RowMatrixX3d>& translations, Index F, Index K,
                            const Eigen::Ref<const VectorXi>& indptr, const Eigen::Ref<const VectorXi>& candidates) {
  BonePairSums s;
  s.K = K;
  s.slot.assign(static_cast<size_t>(K * K), -1);
  std::vector<std::pair<Index, Index>> pairs;
  for (Index v = 0; v + 1 < indptr.size(); ++v)
    for (Index i = indptr(v); i < indptr(v + 1); ++i)
      for (Index j = indptr(v); j < indptr(v + 1); ++j) {
        int& k = s.slot[static_cast<size_t>(candidates(i) * K + candidates(j))];
        if (k < 0) {
          k = static_cast<int>(pairs.size());
          pairs.emplace_back(candidates(i), candidates(j));
        }
      }
  const Index P = static_cast<Index>(pairs.size());
  s.rr.assign(static_cast<size_t>(P), Eigen::Matrix3d::Zero());
  s.rt.assign(static_cast<size_t>(P), Eigen::Vector3d::Zero());
  s.tt.assign(static_cast<size_t>(P), 0.0);
#pragma omp parallel for schedule(static)
  for (Index k = 0; k < P; ++k) {
    const Index a = pairs[static_cast<size_t>(k)].first, b = pairs[static_cast<size_t>(k)].second;
    for (Index f = 0; f < F; ++f) {
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> Ra(rotations.row(f * K + a).data());
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> Rb(rotations.row(f * K + b).data());
      const Eigen::Vector3d ta = translations.row(f * K + a).transpose(), tb = translations.row(f * K + b).transpose();
      s.rr[static_cast<size_t>(k)].noalias() += Ra.transpose() * Rb;
      s.rt[static_cast<size_t>(k)].noalias() += Ra.transpose() * tb;
      s.tt[static_cast<size_t>(k)] += ta.dot(tb);
    }
  }
  return s;
}

// One vertex's weights over its candidates, into its row of ``out``.
template <int Cap>
void vertex_weights(Index v, const Eigen::Ref<const RowMatrixX3d>& rest, const Eigen::Ref<const RowMatrixX3d>& targets,
                    const Eigen::Ref<const RowMatrixXd>& rotations, const Eigen::Ref<const RowMatrixX3d>& translations,
                    const Eigen::Ref<const VectorXi>& indptr, const Eigen::Ref<const VectorXi>& candidates,
                    const BonePairSums& sums, Index max_influences, RowMatrixXd& out) {
  const Index n = rest.rows(), F = targets.rows() / n, K = sums.K;
  const Index begin = indptr(v), c = indptr(v + 1) - begin;
  const Eigen::Vector3d p = rest.row(v).transpose();
  SmallMatrix<Cap> gram(c, c);
  SmallVector<Cap> rhs = SmallVector<Cap>::Zero(c);
  for (Index a = 0; a < c; ++a) {
    const Index ja = candidates(begin + a);
    for (Index b = a; b < c; ++b) gram(a, b) = gram(b, a) = sums.gram(ja, candidates(begin + b), p);
  }
  for (Index f = 0; f < F; ++f) {
    const Eigen::Vector3d y = targets.row(f * n + v).transpose();
    for (Index a = 0; a < c; ++a) {
      const Index row = f * K + candidates(begin + a);
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(rotations.row(row).data());
      rhs(a) += y.dot(R * p + translations.row(row).transpose());
    }
  }
  SmallVector<Cap> w = penalized_weights<Cap>(gram, rhs);
  if ((w.array() > 0).count() > max_influences) {
    SmallIndices<Cap> order(c);
    std::iota(order.data(), order.data() + c, Index(0));
    std::stable_sort(order.data(), order.data() + c, [&](Index a, Index b) { return w(a) > w(b); });
    SmallMatrix<Cap> kept_gram(max_influences, max_influences);
    SmallVector<Cap> kept_rhs(max_influences);
    for (Index a = 0; a < max_influences; ++a) {
      kept_rhs(a) = rhs(order(a));
      for (Index b = 0; b < max_influences; ++b) kept_gram(a, b) = gram(order(a), order(b));
    }
    const SmallVector<Cap> wk = penalized_weights<Cap>(kept_gram, kept_rhs);
    w.setZero();
    for (Index a = 0; a < max_influences; ++a) w(order(a)) = wk(a);
  }
  const double sum = w.sum();
  for (Index a = 0; a < c; ++a) out(v, candidates(begin + a)) += sum > 0 ? w(a) / sum : 1.0 / c;
}

}  // namespace

RowMatrixXd blend_weights(const Eigen::Ref<const RowMatrixX3d>& rest, const Eigen::Ref<const RowMatrixX3d>& targets,
                          const Eigen::Ref<const RowMatrixXd>& rotations,
                          const Eigen::Ref<const RowMatrixX3d>& translations, const Eigen::Ref<const VectorXi>& indptr,
                          const Eigen::Ref<const VectorXi>& candidates, Index max_influences) {
  const Index n = rest.rows();
  if (n == 0 || targets.rows() % n != 0)
    throw std::invalid_argument("blend_weights: targets rows (" + std::to_string(targets.rows()) +
                                ") must be a positive multiple of the vertex count (" + std::to_string(n) + ")");
  const Index F = targets.rows() / n;
  if (rotations.cols() != 9 || rotations.rows() != translations.rows() || F == 0 || rotations.rows() % F != 0)
    throw std::invalid_argument("blend_weights: rotations must be (F*K, 9) and translations (F*K, 3) with F = " +
                                std::to_string(F));
  const Index K = rotations.rows() / F;
  if (indptr.size() != n + 1 || indptr(0) != 0 || indptr(n) != candidates.size())
    throw std::invalid_argument("blend_weights: indptr must have n+1 entries from 0 to the number of candidates");
  for (Index i = 0; i < n; ++i)
    if (indptr(i + 1) <= indptr(i))
      throw std::invalid_argument("blend_weights: vertex " + std::to_string(i) + " has no candidate bone");
  if (candidates.size() && (candidates.minCoeff() < 0 || candidates.maxCoeff() >= K))
    throw std::invalid_argument("blend_weights: candidate bone out of range [0, " + std::to_string(K) + ")");
  if (max_influences < 1) throw std::invalid_argument("blend_weights: max_influences must be at least 1");

  const BonePairSums sums = bone_pair_sums(rotations, translations, F, K, indptr, candidates);
  RowMatrixXd out = RowMatrixXd::Zero(n, K);
#pragma omp parallel for schedule(dynamic, 256)
  for (Index v = 0; v < n; ++v) {
    if (indptr(v + 1) - indptr(v) <= kSmall)
      vertex_weights<kSmall>(v, rest, targets, rotations, translations, indptr, candidates, sums, max_influences, out);
    else
      vertex_weights<Eigen::Dynamic>(v, rest, targets, rotations, translations, indptr, candidates, sums,
                                     max_influences, out);
  }
  return out;
}

KabschMoments blend_bone_moments(const Eigen::Ref<const RowMatrixX3d>& rest,
                                 const Eigen::Ref<const RowMatrixX3d>& targets,
                                 const Eigen::Ref<const RowMatrixXd>& rotations,
                                 const Eigen::Ref<const RowMatrixX3d>& translations,
                                 const Eigen::Ref<const RowMatrixXd>& weights) {
  const Index n = rest.rows(), K = weights.cols();
  if (n == 0 || targets.rows() % n != 0 || weights.rows() != n)
    throw std::invalid_argument("blend_bone_moments: targets must be (F*n, 3) and weights (n, K) for n = " +
                                std::to_string(n));
  const Index F = targets.rows() / n;
  if (rotations.cols() != 9 || rotations.rows() != F * K || translations.rows() != F * K)
    throw std::invalid_argument("blend_bone_moments: rotations must be (F*K, 9) and translations (F*K, 3), F = " +
                                std::to_string(F) + ", K = " + std::to_string(K));
  constexpr double kMin = 1e-6;
  KabschMoments m;
  m.mass = Eigen::VectorXd::Zero(K);
  m.source_sum = RowMatrixX3d::Zero(K, 3);
  m.target_sum.setZero(K, 3 * F);
  m.cross.setZero(3 * K, 3 * F);
  for (Index v = 0; v < n; ++v)
    for (Index j = 0; j < K; ++j) {
      const double w = weights(v, j);
      if (w <= kMin) continue;
      m.mass[j] += w * w;
      for (int a = 0; a < 3; ++a) m.source_sum(j, a) += w * w * rest(v, a);
    }
  RowMatrixX3d centroid(K, 3);
  for (Index j = 0; j < K; ++j) centroid.row(j) = m.source_sum.row(j) / (m.mass[j] > 0.0 ? m.mass[j] : 1.0);
  // Each vertex's bones (CSR); then frame by frame, each frame's columns summed over
  // the vertices in order by one thread.
  std::vector<Index> offsets(static_cast<size_t>(n) + 1, 0), bones;
  for (Index v = 0; v < n; ++v) {
    for (Index j = 0; j < K; ++j)
      if (weights(v, j) > kMin) bones.push_back(j);
    offsets[static_cast<size_t>(v) + 1] = static_cast<Index>(bones.size());
  }
#pragma omp parallel for schedule(static)
  for (Index f = 0; f < F; ++f) {
    Eigen::Matrix<double, Eigen::Dynamic, 3> pred(K, 3);
    for (Index v = 0; v < n; ++v) {
      const Index begin = offsets[static_cast<size_t>(v)], count = offsets[static_cast<size_t>(v) + 1] - begin;
      if (count == 0) continue;
      const Eigen::Vector3d p = rest.row(v).transpose();
      Eigen::Vector3d blended = Eigen::Vector3d::Zero();
      for (Index b = 0; b < count; ++b) {
        const Index row = f * K + bones[static_cast<size_t>(begin + b)];
        const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(rotations.row(row).data());
        const Eigen::Vector3d x = R * p + translations.row(row).transpose();
        pred.row(b) = x.transpose();
        blended += weights(v, bones[static_cast<size_t>(begin + b)]) * x;
      }
      const Eigen::Vector3d rest_of = targets.row(f * n + v).transpose() - blended;
      for (Index b = 0; b < count; ++b) {
        const Index j = bones[static_cast<size_t>(begin + b)];
        const double w = weights(v, j), w2 = w * w;
        const Eigen::Vector3d q = rest_of / w + pred.row(b).transpose();
        for (int c = 0; c < 3; ++c) m.target_sum(j, 3 * f + c) += w2 * q[c];
        for (int a = 0; a < 3; ++a) {  // along rows of the row-major moments
          const double pa = p[a] - centroid(j, a);
          for (int c = 0; c < 3; ++c) m.cross(3 * j + a, 3 * f + c) += pa * w2 * q[c];
        }
      }
    }
  }
  return m;
}

}  // namespace rigidseg
