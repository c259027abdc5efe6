#pragma once
/// @file spectral.hpp
/// Shi-Malik normalized spectral clustering of one connected cluster: eigensolve
/// (Spectra), number of parts from the eigengap, k-means++ (seeded), split into
/// connected pieces, absorption of pieces under the minimum size.
#include <cstdint>
#include <string>
#include <vector>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// How the eigengap decides the number of parts.
enum class EigengapMode {
  /// score(K) = lambda_K / lambda_{K-1} (0-based eigenvalues, lambda_0 = 0): the jump
  /// between the K smallest eigenvalues and the rest, independent of the graph's size
  /// and of the weights' scale.
  Relative,
  /// score(K) = lambda_K - lambda_{K-1}: the textbook gap (depends on mesh resolution).
  Absolute
};

struct SpectralOptions {
  int max_clusters = 12;             ///< largest K the eigengap may choose (>= 2)
  int num_clusters = 0;              ///< > 0 forces K (no eigengap test)
  EigengapMode eigengap_mode = EigengapMode::Relative;
  double eigengap_threshold = 3.0;   ///< split only if the best score reaches it
  /// Mass of every vertex (e.g. its share of the surface area, so that sizes do not
  /// depend on the triangulation); empty: every vertex weighs 1.
  Eigen::VectorXd vertex_mass;
  double min_cluster_size = 1.0;     ///< pieces of less mass than this are absorbed
  /// Adjacent pieces whose shared boundary is no motion discontinuity are joined again:
  /// contrast = median distance on their shared edges / median distance on the edges
  /// inside them; pairs under this contrast merge (lowest first). 0 disables the test.
  double min_cut_contrast = 0.0;
  std::uint64_t seed = 0;            ///< k-means++ seeding
  int kmeans_restarts = 4;           ///< best of this many seeded runs (lowest inertia)
  int kmeans_max_iterations = 100;
  double shift = -1e-6;              ///< shift-invert sigma, slightly below 0
  /// At or under this many vertices, a dense eigensolver (every eigenvector, O(n^3));
  /// above, Spectra's Lanczos, already about 10 times faster at 100-200 vertices.
  int dense_below = 50;
};

struct SpectralResult {
  /// piece per vertex, 0..num_pieces-1, largest piece first; all 0 when left whole
  VectorXi labels;
  Index num_pieces = 1;
  int chosen_k = 1;                  ///< K from the eigengap (or forced), 1 = left whole
  double best_score = 0.0;           ///< eigengap score of chosen K (or best K when whole)
  Eigen::VectorXd eigenvalues;       ///< smallest eigenvalues of L_rw, ascending
  Index pieces_before_absorption = 1;
  Index pieces_joined_by_contrast = 0;  ///< merges done by the cut-contrast test
  bool converged = true;             ///< false if the eigensolver did not converge
  std::string message;               ///< why it was left whole, or solver trouble
};

/// Normalized spectral clustering of one connected graph.
/// @param edges          @c size = [#E, 2], local indices in [0, num_vertices)
/// @param weights        @c size = [#E], positive
/// @param edge_distances @c size = [#E], motion distances, used to choose where a small
///                       piece goes: the adjacent piece with the smallest mean distance
///                       over their shared edges
/// @throws std::invalid_argument on inconsistent sizes or bad options
SpectralResult spectral_split(const Eigen::Ref<const RowMatrixX2i>& edges,
                              const Eigen::Ref<const Eigen::VectorXd>& weights,
                              const Eigen::Ref<const Eigen::VectorXd>& edge_distances,
                              Index num_vertices, const SpectralOptions& options);

/// Lloyd k-means with k-means++ seeding on the rows of @p points; deterministic for a
/// given seed. Returns the label per row (0..k-1) and writes the inertia.
VectorXi kmeans(const Eigen::Ref<const Eigen::MatrixXd>& points, int k, std::uint64_t seed,
                int restarts, int max_iterations, double* inertia = nullptr);

/// Choose K from ascending eigenvalues: returns K in [2, max_k] maximizing the score and
/// writes it to @p score (see EigengapMode).
int eigengap_choice(const Eigen::Ref<const Eigen::VectorXd>& eigenvalues, int max_k,
                    EigengapMode mode, double* score);

}  // namespace rigidseg
