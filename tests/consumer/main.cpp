// Recovers a known rigid motion through the installed headers and library.
#include <rigidseg/rigid.hpp>

#include <Eigen/Geometry>
#include <cstdio>

int main() {
  rigidseg::RowMatrixX3d p(4, 3);
  p << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(0.5, -1.0, 2.0);
  rigidseg::RowMatrixX3d q = (p * R.transpose()).rowwise() + t.transpose();
  const rigidseg::RigidFit fit = rigidseg::fit_rigid(p, q);
  const double err = (fit.transform.topLeftCorner<3, 3>() - R).norm() +
                     (fit.transform.topRightCorner<3, 1>() - t).norm();
  std::printf("rigidseg consumer: rotation+translation error %.3g\n", err);
  return err < 1e-9 ? 0 : 1;
}
