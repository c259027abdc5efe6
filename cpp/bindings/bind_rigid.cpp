#include <pybind11/eigen.h>

#include "bindings.hpp"
#include "rigidseg/blend_weights.hpp"
#include "rigidseg/motion_costs.hpp"
#include "rigidseg/rigid.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace {
// Kabsch moments as the tuple rigidseg.evaluation.motions_from_moments takes.
py::tuple moments_tuple(const KabschMoments& m) { return py::make_tuple(m.mass, m.source_sum, m.target_sum, m.cross); }
}  // namespace

namespace rigidseg::bindings {
void bind_rigid(py::module_& m) {
  m.def(
      "fit_rigid",
      [](const Eigen::Ref<const RowMatrixX3d>& source, const Eigen::Ref<const RowMatrixX3d>& target) {
        const RigidFit fit = fit_rigid(source, target);
        return py::make_tuple(fit.transform, fit.rms, fit.rank);
      },
      py::arg("source"), py::arg("target"),
      "Best rigid transform source -> target; returns (T (4,4), rms, rank).");
  m.def(
      "kabsch_moments",
      [](const Eigen::Ref<const RowMatrixX3d>& source, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const VectorXi>& labels, Index num_clusters, const Eigen::Ref<const Eigen::VectorXd>& weights) {
        KabschMoments m;
        {
          py::gil_scoped_release release;
          m = kabsch_moments(source, targets, labels, num_clusters, weights);
        }
        return moments_tuple(m);
      },
      py::arg("source"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"), py::arg("weights"),
      "Per-cluster Kabsch moments -> (mass (K,), sum w p (K,3), sum w q (K,3F), cross (3K,3F)).");
  m.def(
      "kabsch_motions",
      [](const Eigen::VectorXd& mass, const RowMatrixX3d& source_sum, const RowMatrixXd& target_sum,
         const RowMatrixXd& cross, Index num_frames) {
        KabschMoments moments{mass, source_sum, target_sum, cross};
        KabschMotions motions;
        {
          py::gil_scoped_release release;
          motions = kabsch_motions(moments, num_frames);
        }
        return py::make_tuple(motions.rotations, motions.translations);
      },
      py::arg("mass"), py::arg("source_sum"), py::arg("target_sum"), py::arg("cross"), py::arg("num_frames"),
      "Rigid motions from Kabsch moments -> (rotations (F*K, 9), translations (F*K, 3)).");
  m.def(
      "motion_costs",
      [](const Eigen::Ref<const RowMatrixX3d>& frames, Index num_vertices, Index reference,
         const Eigen::Ref<const RowMatrixXd>& rotations, const Eigen::Ref<const RowMatrixX3d>& translations) {
        py::gil_scoped_release release;
        return motion_costs(frames, num_vertices, reference, rotations, translations);
      },
      py::arg("frames"), py::arg("num_vertices"), py::arg("reference"), py::arg("rotations"), py::arg("translations"),
      "Each vertex's summed squared residual under each motion -> (n, C); see rigidseg/motion_costs.hpp.");
  m.def(
      "own_motion_costs",
      [](const Eigen::Ref<const RowMatrixX3d>& frames, Index num_vertices, Index reference,
         const Eigen::Ref<const RowMatrixXd>& rotations, const Eigen::Ref<const RowMatrixX3d>& translations,
         const Eigen::Ref<const VectorXi>& labels) {
        py::gil_scoped_release release;
        return own_motion_costs(frames, num_vertices, reference, rotations, translations, labels);
      },
      py::arg("frames"), py::arg("num_vertices"), py::arg("reference"), py::arg("rotations"), py::arg("translations"),
      py::arg("labels"), "Each vertex's summed squared residual under its own cluster's motion -> (n,).");
  m.def(
      "blend_weights",
      [](const Eigen::Ref<const RowMatrixX3d>& rest, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const RowMatrixXd>& rotations, const Eigen::Ref<const RowMatrixX3d>& translations,
         const Eigen::Ref<const VectorXi>& indptr, const Eigen::Ref<const VectorXi>& candidates, Index max_influences) {
        py::gil_scoped_release release;
        return blend_weights(rest, targets, rotations, translations, indptr, candidates, max_influences);
      },
      py::arg("rest"), py::arg("targets"), py::arg("rotations"), py::arg("translations"), py::arg("indptr"),
      py::arg("candidates"), py::arg("max_influences"),
      "Skinning weights over candidate bones (CSR) -> (n, K); see rigidseg/blend_weights.hpp.");
  m.def(
      "blend_bone_moments",
      [](const Eigen::Ref<const RowMatrixX3d>& rest, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const RowMatrixXd>& rotations, const Eigen::Ref<const RowMatrixX3d>& translations,
         const Eigen::Ref<const RowMatrixXd>& weights) {
        KabschMoments m;
        {
          py::gil_scoped_release release;
          m = blend_bone_moments(rest, targets, rotations, translations, weights);
        }
        return moments_tuple(m);
      },
      py::arg("rest"), py::arg("targets"), py::arg("rotations"), py::arg("translations"), py::arg("weights"),
      "Kabsch moments of each bone's share of the blend -> as kabsch_moments; see rigidseg/blend_weights.hpp.");
  m.def("se3_log", &se3_log, py::arg("transform"), "SE(3) logarithm -> twist (omega, u), (6,).");
  m.def("se3_exp", &se3_exp, py::arg("twist"), "SE(3) exponential of a twist (omega, u).");
}
}  // namespace rigidseg::bindings
