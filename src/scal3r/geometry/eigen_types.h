// Fixed-size Eigen types used across the geometry API.
#pragma once

#include <Eigen/Core>

namespace scal3r {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Vector7d = Eigen::Matrix<double, 7, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Matrix7d = Eigen::Matrix<double, 7, 7>;
using Matrix3x4d = Eigen::Matrix<double, 3, 4>;

}  // namespace scal3r
