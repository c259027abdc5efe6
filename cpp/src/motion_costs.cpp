#include "rigidseg/motion_costs.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

namespace rigidseg {
namespace {

// x86-64 builds carry an AVX2 copy of the block kernel, chosen at load time. The copies
// do the same IEEE operations in the same order (this file is built without FMA
// contraction), so every machine gets the same bits.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define RIGIDSEG_VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define RIGIDSEG_VECTOR_CLONES
#endif

constexpr Index kBlock = 32;  // vertices per block: one block's sums stay in L1

// The squared residual || R p + t - q ||^2, in the one order both kernels use.
inline double residual_sq(const double* R, const double* t, double px, double py, double pz, double qx, double qy,
                          double qz) {
  const double rx = ((R[0] * px + R[1] * py) + R[2] * pz) + (t[0] - qx);
  const double ry = ((R[3] * px + R[4] * py) + R[5] * pz) + (t[1] - qy);
  const double rz = ((R[6] * px + R[7] * py) + R[8] * pz) + (t[2] - qz);
  return (rx * rx + ry * ry) + rz * rz;
}

// Sums over the frames for vertices begin .. begin + m - 1 (m <= kBlock) under all C
// motions, into acc[c * kBlock + i].
RIGIDSEG_VECTOR_CLONES
void block_costs(const double* frames, Index n, Index F, Index reference, const double* rotations,
                 const double* translations, Index C, Index begin, Index m, double* acc) {
  double px[kBlock], py[kBlock], pz[kBlock], qx[kBlock], qy[kBlock], qz[kBlock];
  const double* p = frames + 3 * (reference * n + begin);
  for (Index i = 0; i < m; ++i) px[i] = p[3 * i], py[i] = p[3 * i + 1], pz[i] = p[3 * i + 2];
  std::fill(acc, acc + C * kBlock, 0.0);
  for (Index f = 0; f < F; ++f) {
    const double* q = frames + 3 * (f * n + begin);
    for (Index i = 0; i < m; ++i) qx[i] = q[3 * i], qy[i] = q[3 * i + 1], qz[i] = q[3 * i + 2];
    for (Index c = 0; c < C; ++c) {
      const double* R = rotations + 9 * (f * C + c);
      const double* t = translations + 3 * (f * C + c);
      double* a = acc + c * kBlock;
      for (Index i = 0; i < m; ++i) a[i] += residual_sq(R, t, px[i], py[i], pz[i], qx[i], qy[i], qz[i]);
    }
  }
}

Index checked_frames(const Eigen::Ref<const RowMatrixX3d>& frames, Index n, Index reference,
                     const Eigen::Ref<const RowMatrixXd>& rotations, const Eigen::Ref<const RowMatrixX3d>& translations,
                     const char* what) {
  if (n <= 0 || frames.rows() % n != 0 || frames.rows() == 0)
    throw std::invalid_argument(std::string(what) + ": frames rows (" + std::to_string(frames.rows()) +
                                ") must be a positive multiple of num_vertices (" + std::to_string(n) + ")");
  const Index F = frames.rows() / n;
  if (reference < 0 || reference >= F)
    throw std::invalid_argument(std::string(what) + ": reference " + std::to_string(reference) +
                                " out of range [0, " + std::to_string(F) + ")");
  if (rotations.cols() != 9 || rotations.rows() != translations.rows() || rotations.rows() % F != 0)
    throw std::invalid_argument(std::string(what) + ": rotations must be (F*C, 9) and translations (F*C, 3) with F = " +
                                std::to_string(F) + ", got " + std::to_string(rotations.rows()) + " and " +
                                std::to_string(translations.rows()) + " rows");
  return F;
}

}  // namespace

RowMatrixXd motion_costs(const Eigen::Ref<const RowMatrixX3d>& frames, Index num_vertices, Index reference,
                         const Eigen::Ref<const RowMatrixXd>& rotations,
                         const Eigen::Ref<const RowMatrixX3d>& translations) {
  const Index n = num_vertices;
  const Index F = checked_frames(frames, n, reference, rotations, translations, "motion_costs");
  const Index C = rotations.rows() / F;
  RowMatrixXd out(n, C);
  if (C == 0) return out;
  // contiguous copies: Eigen::Ref rows of an (F C, 9) row-major block may be strided
  const RowMatrixXd R = rotations;
  const RowMatrixX3d T = translations;
  // the frames are read in place when their rows are packed (they are, from NumPy)
  RowMatrixX3d packed;
  const double* q = frames.data();
  if (frames.outerStride() != 3) {
    packed = frames;
    q = packed.data();
  }
  const Index blocks = (n + kBlock - 1) / kBlock;
#pragma omp parallel if (n * F * C > 100000)
  {
    std::vector<double> acc(static_cast<size_t>(C * kBlock));
#pragma omp for schedule(static)
    for (Index b = 0; b < blocks; ++b) {
      const Index begin = b * kBlock, m = std::min(kBlock, n - begin);
      block_costs(q, n, F, reference, R.data(), T.data(), C, begin, m, acc.data());
      for (Index i = 0; i < m; ++i)
        for (Index c = 0; c < C; ++c) out(begin + i, c) = acc[static_cast<size_t>(c * kBlock + i)];
    }
  }
  return out;
}

Eigen::VectorXd own_motion_costs(const Eigen::Ref<const RowMatrixX3d>& frames, Index num_vertices, Index reference,
                                 const Eigen::Ref<const RowMatrixXd>& rotations,
                                 const Eigen::Ref<const RowMatrixX3d>& translations,
                                 const Eigen::Ref<const VectorXi>& labels) {
  const Index n = num_vertices;
  const Index F = checked_frames(frames, n, reference, rotations, translations, "own_motion_costs");
  const Index C = rotations.rows() / F;
  if (labels.size() != n)
    throw std::invalid_argument("own_motion_costs: labels must have one entry per vertex (" + std::to_string(n) +
                                "), got " + std::to_string(labels.size()));
  if (n > 0 && (labels.minCoeff() < 0 || labels.maxCoeff() >= C))
    throw std::invalid_argument("own_motion_costs: labels out of range [0, " + std::to_string(C) + ")");
  Eigen::VectorXd out(n);
#pragma omp parallel for schedule(static) if (n * F > 100000)
  for (Index v = 0; v < n; ++v) {
    const Index c = labels[v];
    const double px = frames(reference * n + v, 0), py = frames(reference * n + v, 1), pz = frames(reference * n + v, 2);
    double sum = 0.0;
    for (Index f = 0; f < F; ++f)
      sum += residual_sq(rotations.row(f * C + c).data(), translations.row(f * C + c).data(), px, py, pz,
                         frames(f * n + v, 0), frames(f * n + v, 1), frames(f * n + v, 2));
    out[v] = sum;
  }
  return out;
}

}  // namespace rigidseg
