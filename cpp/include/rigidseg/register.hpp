#pragma once
/// @file register.hpp
/// Non-rigid registration of one mesh onto another after Cagniart, Boyer and Ilic,
/// "Free-form mesh tracking: a patch-based approach" (CVPR 2010), as Arcila et al. use it
/// (paper Section 4.1): frame k is deformed onto frame k+1, giving F'_k.
///
/// Model. The source surface is cut into patches (geodesic farthest-point sampling on the
/// mesh graph, so patches never straddle two parts that merely touch in space). Patch p
/// carries a rigid transform T_p; a vertex v of patch p(v) is predicted by patch q as
/// T_q x_v. Each ICP iteration
///   1. predicts every vertex with its own patch and pairs it with its nearest target
///      vertex (FLANN); optionally also pairs every target vertex with its nearest
///      predicted source vertex (target_to_source_weight), which pulls the source into
///      target regions it does not cover yet. Each pair gets a weight w in [0, 1], the
///      product of
///        - 1 up to d^2 = d_max^2 / 2, then 2 (1 - d^2 / d_max^2), d the pair's distance,
///          d_max = max_distance_factor * the level's patch radius;
///        - (cos a - cos a_max) / (1 - cos a_max), a the angle between the normals,
///          a_max = max_normal_angle_deg;
///        - min(1, (d_2^2 - d^2) / (0.1 e^2)), d_2 the distance to the second nearest
///          point, e the queried mesh's mean edge length;
///        - both vertices' normal reliability a^2 / (a^2 + (0.01 mean a)^2), a the length
///          of the area-weighted normal sum;
///   2. takes gauss_newton_steps Gauss-Newton steps on 6 parameters per patch
///      (rotation vector about the patch's current centre, translation) minimizing
///        E = sum_pairs w [ (n_y . (T_p x - y))^2 + point_to_point_weight |T_p x - y|^2 ] / sum w
///          + rigidity_weight * sum_{p~q} sum_{v in P_p u P_q} |T_p x_v - T_q x_v|^2 / #V_pairs.
///      The rigidity sum is exact and O(1) per neighbouring pair: it only depends on the
///      second moments of the homogeneous rest positions of P_p u P_q.
/// Levels run coarse to fine over patch radii, each for exactly iterations_per_level
/// iterations; each level starts from the previous level's blended positions (every new
/// patch fits its rigid transform to them). Output positions blend each vertex's own patch
/// with its neighbouring patches, weights exp(-|x_v - c_q|^2 / (2 (blend_sigma * radius)^2)).
///
/// Continuity. The result is a continuous function of the input, so rounding-level changes
/// of the input (a similarity transform, another summation order) change it at rounding
/// level, not through a cascade of discrete decisions:
///   - every length is relative: the work runs in the source's frame (centred on its
///     surface centroid, unit surface area), which makes the result similarity-equivariant;
///   - no pair is accepted or rejected by a threshold: the weights above fall
///     continuously to 0 at the distance and angle limits, and at a tie between two
///     nearest points, where a nearest-neighbour switch then changes nothing;
///   - normals of zero-area slivers, which are rounding noise, get no weight (nor do
///     vertices in no face: a point cloud takes no pairs);
///   - fixed iteration counts (no early stop on a tolerance), direct sparse LDLT solves up
///     to direct_max_patches patches and a fixed number of conjugate-gradient iterations
///     beyond;
///   - the patches come from geodesic distances rounded to 2^-20 mean edge lengths, so
///     that exactly tied path lengths (regular grids, mirrored parts) are broken by vertex
///     order rather than by rounding errors;
///   - each patch's start fit uses moments centred on the patch, so that a patch of one or
///     two vertices gets no rotation made of rounding noise.
/// What stays discrete, decided on generic values only: the patch structure, the choice
/// between two starts (@p predicted), and fit_rigid's rank decisions on degenerate patches.
///
/// Thread-safety: register_meshes is a pure function; it runs OpenMP loops inside
/// (set options.threads or OMP_NUM_THREADS). Every sum runs in a fixed order (per patch,
/// in sample order), so the result does not depend on the thread count.
#include <limits>
#include <string>
#include <vector>

#include "rigidseg/types.hpp"

namespace rigidseg {

struct RegisterOptions {
  /// Patch radii, coarse to fine, as fractions of the source's surface scale
  /// sqrt(area). A level with radius <= 0 or >= 1e6 is one rigid patch per connected
  /// component (a rigid ICP pre-alignment). About 1 / (pi f^2) patches per level.
  std::vector<double> patch_radii = {0.0, 0.2, 0.1, 0.05, 0.025};
  /// Radii never go below this many mean edge lengths of the source (coarse meshes).
  double min_radius_edges = 2.0;
  /// ICP iterations (correspondence updates) per level.
  int iterations_per_level = 4;
  /// Gauss-Newton steps per ICP iteration.
  int gauss_newton_steps = 1;
  /// Weight of the rigidity term relative to the data term (both normalized).
  double rigidity_weight = 0.3;
  /// Robust rigidity: each neighbouring pair's rigidity weight is multiplied by
  /// 1 / (1 + (e / (robust_rigidity * median e))^2), e the pair's rms disagreement at the
  /// current estimate, re-weighted every Gauss-Newton step, so that patches on either
  /// side of an articulation may move apart. 0 = the plain quadratic term.
  double robust_rigidity = 0.0;
  /// Point-to-point share of the data term (the rest is point-to-plane).
  double point_to_point_weight = 0.1;
  /// Weight of the target-to-source pairs relative to the source-to-target pairs
  /// (0 disables them).
  double target_to_source_weight = 0.5;
  /// A pair's weight falls linearly in the cosine of its normals' angle to 0 at this
  /// angle (degrees).
  double max_normal_angle_deg = 60.0;
  /// A pair's weight falls to 0 at this distance, in the level's patch radius.
  double max_distance_factor = 1.0;
  /// Data samples per level: at most max(min_samples, samples_per_patch * #patches)
  /// source (and target) vertices, a deterministic stride subset; the finest level
  /// uses every vertex.
  Index samples_per_patch = 24;
  Index min_samples = 3000;
  /// The last level uses every vertex (as the finest). False for a registration split in
  /// stages (the coarse stage of a chain, continued later from its result by a call with
  /// the remaining levels and @p initial): its last level then samples as it would inside
  /// the whole run, so the stages compute what one call computes (up to rounding: the
  /// result goes through the input's frame in between).
  bool last_level_uses_every_vertex = true;
  /// Levenberg damping added to the normal equations, relative to their mean diagonal.
  double damping = 1e-6;
  /// Levels with at most this many patches solve the normal equations directly (sparse
  /// LDLT); finer levels run cg_iterations block-Jacobi preconditioned conjugate-gradient
  /// iterations, which is enough there because the coarser levels have already removed
  /// the smooth error.
  Index direct_max_patches = 300;
  int cg_iterations = 40;  ///< conjugate-gradient iterations per Gauss-Newton step (a fixed count)
  /// Blending width of the output positions, in patch radii.
  double blend_sigma = 1.0;
  /// OpenMP threads (0 = the OpenMP default).
  int threads = 0;
};

struct RegisterLevelStats {
  double radius = 0.0;        ///< patch radius (model length units)
  Index num_patches = 0;
  int iterations = 0;         ///< ICP iterations run (iterations_per_level unless a factorization failed)
  double rms = 0.0;           ///< weighted rms distance of the source pairs at the last step
  double accepted = 0.0;      ///< mean weight of the source samples' pairs, in [0, 1]
};

struct RegisterResult {
  RowMatrixX3d registered;         ///< F'_k: source vertices moved onto the target, [#Vs, 3]
  VectorXi patch_of_vertex;        ///< finest level's patch per source vertex, [#Vs]
  RowMatrixX16d patch_transforms;  ///< finest level's patch transforms, row-major 4x4, [#patches, 16]
  std::vector<RegisterLevelStats> levels;
  double mean_edge_length = 0.0;   ///< of the source
  bool converged = true;           ///< false if a factorization failed (the step was skipped)
  std::string message;
  /// With a @p predicted start: whether it was kept, and the coverage distances of the
  /// two starts before the first non-rigid level (mean distance from the source to the
  /// nearest target vertex plus the target's to the nearest source vertex, both over
  /// min_samples evenly strided vertices); NaN when not compared.
  bool used_prediction = false;
  double start_distance = std::numeric_limits<double>::quiet_NaN();
  double prediction_distance = std::numeric_limits<double>::quiet_NaN();
};

/// Deform the source mesh onto the target mesh.
/// @param source_vertices @c size = [#Vs, 3]
/// @param source_faces    @c size = [#Fs, 3]
/// @param target_vertices @c size = [#Vt, 3]
/// @param target_faces    @c size = [#Ft, 3]
/// @param initial         optional start, @c size = [#Vs, 3]: the source's current
///                        positions (template tracking: the source is the rest template,
///                        @p initial its positions in the previous frame). The first level
///                        fits its patches to them; the rigidity term keeps comparing
///                        patches on the rest positions, so parts stay rigid with respect
///                        to the template instead of accumulating shape drift. Null: the
///                        source's own positions.
/// @param predicted       optional second start, @c size = [#Vs, 3]: a prediction of the
///                        source's positions on the target, e.g. the source moved by the
///                        previous pair's displacements (constant velocity). Between
///                        frames, a fast limb can move further than nearest-neighbour
///                        correspondences reach and be registered onto a neighbouring
///                        limb; a prediction starts it near its true place. Before the
///                        first non-rigid level, the positions reached by the rigid levels
///                        and the prediction are compared, and the one covering the target
///                        better (smaller coverage distance, see RegisterResult) is
///                        continued; the prediction skips the rigid levels, which would
///                        reduce it to one motion. A wrong prediction (a motion that turns
///                        around) is not kept. Null: one start.
/// @throws std::invalid_argument on empty meshes, out-of-range indices or bad options
RegisterResult register_meshes(const Eigen::Ref<const RowMatrixX3d>& source_vertices,
                               const Eigen::Ref<const RowMatrixX3i>& source_faces,
                               const Eigen::Ref<const RowMatrixX3d>& target_vertices,
                               const Eigen::Ref<const RowMatrixX3i>& target_faces,
                               const RegisterOptions& options = RegisterOptions(),
                               const RowMatrixX3d* initial = nullptr,
                               const RowMatrixX3d* predicted = nullptr);

/// Area-weighted vertex normals (unit; zero for vertices in no face, and for vertices whose
/// faces are degenerate: summed normal under 1e-8 times the summed edge
/// products, so that its direction would be rounding noise).
/// @return @c size = [#V, 3]
RowMatrixX3d vertex_normals(const Eigen::Ref<const RowMatrixX3d>& vertices,
                            const Eigen::Ref<const RowMatrixX3i>& faces);

/// Geodesic farthest-point patches: centres are added at the vertex farthest (along mesh
/// edges) from all current centres until every vertex is within @p radius of one;
/// vertices go to their geodesically nearest centre. Vertices of separate components get
/// separate patches. Deterministic. Path lengths are integers in units of 2^-20 mean
/// edge lengths (of @p edges): exact ties go to the larger vertex index (farthest
/// vertex) and to the earlier centre (nearest centre), whatever the rounding errors of the
/// coordinates.
/// @param edges @c size = [#E, 2]
/// @return patch index per vertex, [#V]; @p centers receives the centre vertex per patch
VectorXi geodesic_patches(const Eigen::Ref<const RowMatrixX3d>& vertices,
                          const Eigen::Ref<const RowMatrixX2i>& edges, double radius,
                          std::vector<Index>* centers = nullptr);

}  // namespace rigidseg
